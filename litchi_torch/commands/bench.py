"""``litchi bench``: time the pipeline's stages in torch and onnxruntime, 1 and 2 threads.

Medians after warm-up; thread counts are set explicitly (``torch.set_num_threads``, onnxruntime
``intra_op_num_threads``). One thread stands for the embedded target.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from litchi_torch.commands._arguments import thread_count, whole
from litchi_torch.commands._recognizer_options import config_overrides
from litchi_torch.errors import InputError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got '{text}'") from None
    if not (40 <= w <= 8192 and 40 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size must be from 40x40 to 8192x8192, got '{text}'")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "stage",
        choices=["features", "pipeline", "memory", "budget"],
        help="what to measure: the features' time, a stereo pair's time per stage, a pair's peak memory, or each "
        "stage's work and time against a floor on this machine",
    )
    parser.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (default 640x480)")
    parser.add_argument(
        "--threads", type=thread_count, nargs="+", help="thread counts (default 1 2; budget: 1, the only one it takes)"
    )
    parser.add_argument("--repeat", type=whole(1, 10_000), default=20, help="timed runs per figure (default 20)")
    parser.add_argument("--model", type=Path, help="model bundle (needed by the pipeline stage)")
    parser.add_argument(
        "--config",
        type=Path,
        help="features: configuration YAML (default configs/paper.yaml); the pipeline runs its bundle's",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="replace a configuration value (repeatable): of the YAML for features, of the bundle's for the "
        "pipeline, e.g. recognition.judge.flips=1",
    )
    parser.add_argument(
        "--reference",
        action="store_true",
        help="pipeline: also time the same decisions written with OpenCV and scikit-learn, in the same run, and "
        "print the speed-up (needs the extra [reference])",
    )
    parser.add_argument(
        "--profile",
        type=whole(0, 1000),
        default=0,
        metavar="N",
        help="pipeline: also list the N functions of most own time per pair of each fusion (cProfile, untimed runs)",
    )
    parser.add_argument(
        "--fruit",
        type=whole(1, 100),
        nargs="+",
        metavar="N",
        help="pipeline: one rendered pair per count, with N fruit (as many as fit), e.g. --fruit 1 5 30",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON instead of a table")


def bench_features(
    size: tuple[int, int], threads: list[int], repeat: int, config: Path | None = None, overrides: dict | None = None
) -> dict:
    """Time the feature extractor at ``size`` (W, H): torch and onnxruntime per thread count.

    The reference row is the same extractor at stride 1 (every feature at full resolution), timed
    in torch with the same threads.
    """
    import numpy as np
    import torch

    from litchi_torch.config import load_config
    from litchi_torch.evaluation.bench import median_ms, torch_threads
    from litchi_torch.features.extractor import FeatureExtractor
    from litchi_torch.sessions import make_session
    from litchi_torch.training.export import export_onnx

    cfg = load_config(config, overrides).features
    w, h = size
    rgb = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
    fx = FeatureExtractor(cfg).eval()
    full = FeatureExtractor(dataclasses.replace(cfg, stride=1)).eval()
    with tempfile.TemporaryDirectory() as tmp:
        model = export_onnx(fx, rgb, Path(tmp) / "features.onnx", output_names=["features"], min_size=cfg.window)
    rows = []
    for t in threads:
        sess = make_session(model, threads=t)
        x = rgb.numpy()
        with torch_threads(t), torch.inference_mode():
            rows.append(
                {
                    "engine": "torch",
                    "stride": cfg.stride,
                    "threads": t,
                    "median_ms": median_ms(lambda: fx(rgb), repeat=repeat),
                }
            )
            rows.append(
                {
                    "engine": "torch (reference: stride 1)",
                    "stride": 1,
                    "threads": t,
                    "median_ms": median_ms(lambda: full(rgb), warmup=1, repeat=max(3, repeat // 5)),
                }
            )
        rows.append(
            {
                "engine": "onnxruntime",
                "stride": cfg.stride,
                "threads": t,
                "median_ms": median_ms(lambda: sess.run(None, {"rgb": x}), repeat=repeat),
            }
        )
    np.testing.assert_allclose(sess.run(None, {"rgb": rgb.numpy()})[0], fx(rgb).detach().numpy(), atol=1e-3)
    return {"stage": "features", "size": f"{w}x{h}", "window": cfg.window, "rows": rows}


def _table(result: dict) -> str:
    keys = [k for k in result["rows"][0]]
    lines = [f"{result['stage']} at {result['size']}", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in result["rows"]:
        lines.append("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    if "reference" in result:
        lines.append(f"\n{result['reference']}")
    for what, ratio in result.get("speed-up", {}).items():
        lines.append(f"speed-up over the reference, {what}: {ratio:.2f}x")
    for what, ops in result.get("operators", {}).items():
        lines.append(
            f"{what}, operators of most time (ms, basic-level profile): "
            + ", ".join(f"{k} {v:.2f}" for k, v in ops.items())
        )
    for what, functions in result.get("profile", {}).items():
        lines += [f"\nprofile, {what} (per pair; own time excludes the functions it calls)", ""]
        lines += ["| function | calls | own ms | cumulative ms |", "|---|---:|---:|---:|"]
        lines += [
            f"| {f['function']} | {f['calls']:g} | {f['own_ms']:.2f} | {f['cumulative_ms']:.2f} |" for f in functions
        ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if (args.reference or args.profile or args.fruit) and args.stage != "pipeline":
        raise InputError("--reference, --profile and --fruit are for the stereo pair: use them with bench pipeline")
    if args.fruit and len(set(args.fruit)) != len(args.fruit):
        raise InputError(f"--fruit: give each count once, got {' '.join(map(str, args.fruit))}")
    overrides = config_overrides(args.set)
    threads = args.threads or [1, 2]
    if args.stage == "features":
        result = bench_features(args.size, threads, args.repeat, args.config, overrides)
    else:
        from litchi_torch.evaluation.pipeline_bench import bench_memory, bench_pipeline

        if args.config is not None:
            raise InputError(
                "bench pipeline runs the bundle's own configuration: change its values with "
                "--set SECTION.KEY=VALUE, not --config"
            )
        if args.stage in ("memory", "budget") and overrides:
            raise InputError(f"bench {args.stage} runs the bundle as it is: --set is for features and pipeline")
        if args.stage == "memory":
            result = bench_memory(args.size, threads, args.model)
        elif args.stage == "budget":
            from litchi_torch.evaluation.budget import bench_budget

            if args.threads not in (None, [1]):
                raise InputError("bench budget's floors are one core's: run it with --threads 1 (the default)")
            result = bench_budget(args.size, args.repeat, args.model)
        else:
            result = bench_pipeline(
                args.size, threads, args.repeat, args.model, overrides, args.reference, args.profile, args.fruit
            )
    print(json.dumps(result, indent=2) if args.json else _table(result))
    return 0
