"""Train a model bundle: a thin entry point over ``litchi_torch`` (same options as ``litchi train``).

Example:
    python train/train_bundle.py --data hope_diamond:train yisama_lychee:train --out runs/real_bundle
"""

from __future__ import annotations

import sys

from litchi_torch.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
