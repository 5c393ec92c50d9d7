"""The recipe of the model shipped in the package (``litchi_torch/models/default``, its card in
``docs/model_card.md``): the paper's classifiers and the fruit detector on the licensed real
photographs (yisama_lychee, CC BY 4.0) and the ImageNet backbone (Apache-2.0), 10 minutes on 2
AMD EPYC Zen 3 cores (about 25 on cores 2.4 times slower). Three quarters of yisama's training
split are fitted on; the fourth chooses the detector's threshold. The bundle's records name the
data and the SHA-256 of each input list.

Example (writes ``B``; ``--install B`` then replaces the packaged model with it)::

    python train/default_model.py --out B
    python train/default_model.py --install B
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from litchi_torch.cli import main as litchi
from litchi_torch.outputs import replacing_folder
from litchi_torch.runtime.bundle import BUNDLE_KIND, DEFAULT_BUNDLE

#: Only these sets may train a model the package ships (their licences allow it).
FIT = "yisama_lychee:train@~0/4"
HELD_OUT = "yisama_lychee:train@0/4"
SEED = 0


def build(out: Path, quiet: bool) -> None:
    """Train the bundle and fit its detector, as the README's real-photo recipe does."""
    flags = ["--quiet"] if quiet else []
    if litchi(["train", "--data", FIT, "--out", str(out), "--seed", str(SEED), *flags]):
        sys.exit("litchi train failed")
    argv = ["fit-detector", "--model", str(out), "--data", FIT, "--held-out", HELD_OUT, "--seed", str(SEED)]
    if litchi([*argv, *flags]):
        sys.exit("litchi fit-detector failed")


def install(bundle: Path) -> None:
    """Copy ``bundle`` over the packaged model, whole or not at all."""
    with replacing_folder(DEFAULT_BUNDLE, BUNDLE_KIND, [bundle]) as tmp:
        for file in sorted(p for p in bundle.iterdir() if p.is_file()):
            (tmp / file.name).write_bytes(file.read_bytes())


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", type=Path, help="build the bundle here")
    what.add_argument("--install", type=Path, metavar="BUNDLE", help="make this built bundle the packaged model")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args()
    if args.install:
        install(args.install)
        print(f"installed {args.install} as {DEFAULT_BUNDLE}")
        return
    start = time.perf_counter()
    build(args.out, args.quiet)
    print(f"built {args.out} in {(time.perf_counter() - start) / 60:.1f} min")


if __name__ == "__main__":
    run()
