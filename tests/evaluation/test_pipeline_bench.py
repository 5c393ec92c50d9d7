"""`litchi bench pipeline --profile`: where a stereo pair's time goes, per fusion."""

from __future__ import annotations

from litchi_torch.cli import main
from litchi_torch.evaluation.pipeline_bench import bench_pipeline
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE


def test_profile_lists_the_functions_of_most_own_time() -> None:
    result = bench_pipeline((640, 480), [1], 1, DEFAULT_BUNDLE, profile=6)
    assert set(result["profile"]) == {f"{r['fusion']}, 1 thread(s)" for r in result["rows"]}
    for fusion, functions in result["profile"].items():
        assert 0 < len(functions) <= 6
        own = [f["own_ms"] for f in functions]
        assert own == sorted(own, reverse=True) and all(f["cumulative_ms"] >= f["own_ms"] >= 0 for f in functions)
        total = next(r["total"] for r in result["rows"] if fusion.startswith(r["fusion"] + ","))
        assert sum(own) <= 2 * total  # per pair, of the same order as the timed pair (profiling adds overhead)
    # The detector's graph is its cost: onnxruntime's run leads its profile.
    assert "onnxruntime" in result["profile"]["detector, 1 thread(s)"][0]["function"]
    assert "profile" not in bench_pipeline((640, 480), [1], 1, DEFAULT_BUNDLE)


def test_fruit_counts_render_a_pair_each() -> None:
    rows = bench_pipeline((640, 480), [1], 1, DEFAULT_BUNDLE, fruit=[1, 12])["rows"]
    assert [r["fruit"] for r in rows] == [1, 1, 1, 12, 12, 12]
    assert list(rows[0])[:3] == ["fusion", "threads", "fruit"] and all(r["total"] > 0 for r in rows)


def test_profile_is_for_the_pipeline_only(capsys) -> None:
    assert main(["bench", "features", "--profile", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--reference, --profile and --fruit are for the stereo pair" in err, err
