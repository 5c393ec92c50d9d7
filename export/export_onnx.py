"""Re-export a model bundle's graph to ONNX: a thin entry point over ``litchi_torch`` (``litchi export``).

Example:
    python export/export_onnx.py --model runs/real_bundle
"""

from __future__ import annotations

import sys

from litchi_torch.cli import main

if __name__ == "__main__":
    sys.exit(main(["export", *sys.argv[1:]]))
