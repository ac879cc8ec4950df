"""Learning-curve loading, aggregation, CSV, figure and CLI on synthetic TensorBoard logs."""

from __future__ import annotations

import csv
import gzip
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from torch.utils.tensorboard import SummaryWriter

from hexwarp.analysis.curves import (DEFAULT_TAGS, TAG_MEAN_REWARD, AggregatedCurve, MissingTagError, aggregate,
                                     aggregate_runs, chain_resumed_runs, episode_tag, load_scalars, read_curves_csv,
                                     write_curves_csv)
from hexwarp.analysis.plots import plot_curves
from hexwarp.experiments.__main__ import main

METHODS = ("cpg_rl", "foot_rl")
SEEDS = (0, 1, 2)
ITERATIONS = 20
METHOD_BASE = {"cpg_rl": 10.0, "foot_rl": -3.0}
LATE_START = ("cpg_rl", 2)  # this seed logs nothing at iteration 0, as when no episode had ended yet


def known_value(method: str, seed: int, tag_index: int, iteration: int) -> float:
    """Distinct per method/seed/tag, with a seed spread that grows over iterations."""
    return METHOD_BASE[method] + tag_index + 0.1 * iteration + 0.01 * seed * (iteration + 1) * (seed - 1.5)


def logged_iterations(method: str, seed: int) -> range:
    return range(1, ITERATIONS) if (method, seed) == LATE_START else range(ITERATIONS)


def expected_values(method: str, seed: int, tag_index: int) -> np.ndarray:
    """What TensorBoard gives back: the known values rounded to float32."""
    return np.array(
        [known_value(method, seed, tag_index, it) for it in logged_iterations(method, seed)], dtype=np.float32
    ).astype(np.float64)


def run_dir(root: Path, method: str, seed: int) -> Path:
    return root / "logs" / f"hexapod_{method}" / f"2025-01-01_00-00-0{seed}_seed{seed}"


@pytest.fixture(scope="module")
def log_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tb")
    for method in METHODS:
        for seed in SEEDS:
            writer = SummaryWriter(log_dir=str(run_dir(root, method, seed)))
            for it in logged_iterations(method, seed):
                for tag_index, tag in enumerate(DEFAULT_TAGS):
                    writer.add_scalar(tag, known_value(method, seed, tag_index, it), it)
                writer.add_scalar("Perf/total_fps", 1000 + it, it)
            writer.close()
    return root


def load_method(root: Path, method: str) -> list[dict]:
    return [load_scalars(run_dir(root, method, seed)) for seed in SEEDS]


def test_default_tags_follow_rsl_rl_naming() -> None:
    assert DEFAULT_TAGS[0] == "Train/mean_reward"
    assert episode_tag("rew_torques") == "Episode/rew_torques"
    assert episode_tag("Custom/already_namespaced") == "Custom/already_namespaced"
    assert "Episode/rew_tracking_lin_vel" in DEFAULT_TAGS and "Episode/rew_tracking_ang_vel" in DEFAULT_TAGS


def test_load_scalars_returns_logged_steps_and_values(log_root: Path) -> None:
    scalars = load_scalars(run_dir(log_root, "foot_rl", 1), [*DEFAULT_TAGS, "Perf/total_fps"])
    for tag_index, tag in enumerate(DEFAULT_TAGS):
        steps, values = scalars[tag]
        np.testing.assert_array_equal(steps, np.arange(ITERATIONS))
        np.testing.assert_array_equal(values, expected_values("foot_rl", 1, tag_index))
    np.testing.assert_array_equal(scalars["Perf/total_fps"][1], 1000 + np.arange(ITERATIONS))


def test_missing_tag_names_run_and_available_tags(log_root: Path) -> None:
    with pytest.raises(MissingTagError, match=r"Episode/rew_nope.*Perf/total_fps"):
        load_scalars(run_dir(log_root, "cpg_rl", 0), ["Episode/rew_nope"])
    assert load_scalars(run_dir(log_root, "cpg_rl", 0), ["Episode/rew_nope"], strict=False) == {}


def test_load_scalars_rejects_folder_without_events(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="tfevents"):
        load_scalars(tmp_path)


@pytest.mark.parametrize("method", METHODS)
def test_aggregate_matches_numpy_on_common_iterations(log_root: Path, method: str) -> None:
    runs = load_method(log_root, method)
    first = 1 if method == LATE_START[0] else 0
    for tag_index, tag in enumerate(DEFAULT_TAGS):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            curve = aggregate(runs, tag)
        stacked = np.stack([expected_values(method, seed, tag_index)[-(ITERATIONS - first):] for seed in SEEDS])
        np.testing.assert_array_equal(curve.iterations, np.arange(first, ITERATIONS))
        np.testing.assert_allclose(curve.mean, np.mean(stacked, axis=0), rtol=1e-13, atol=0)
        np.testing.assert_allclose(curve.std, np.std(stacked, axis=0), rtol=1e-13, atol=1e-15)
        assert curve.n == len(SEEDS)
        assert bool(caught) == (first == 1), "dropping iterations must be announced, and only then"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sample = aggregate(runs, TAG_MEAN_REWARD, ddof=1)
    stacked = np.stack([run[TAG_MEAN_REWARD][1][-(ITERATIONS - first):] for run in runs])
    np.testing.assert_allclose(sample.std, np.std(stacked, axis=0, ddof=1), rtol=1e-13)


def test_aggregate_errors() -> None:
    with pytest.raises(ValueError):
        aggregate([], TAG_MEAN_REWARD)
    disjoint = [{"t": (np.array([0, 1]), np.zeros(2))}, {"t": (np.array([2, 3]), np.zeros(2))}]
    with pytest.raises(ValueError, match="share no iteration"):
        aggregate(disjoint, "t")
    with pytest.raises(MissingTagError):
        aggregate([{"t": (np.array([0]), np.zeros(1))}], "other")


def test_resumed_run_keeps_latest_value_per_step(tmp_path: Path) -> None:
    first = SummaryWriter(log_dir=str(tmp_path))
    for it in range(5):
        first.add_scalar("Train/mean_reward", 1.0, it)
    first.close()
    resumed = SummaryWriter(log_dir=str(tmp_path))  # second event file in the same folder
    for it in range(3, 8):
        resumed.add_scalar("Train/mean_reward", 2.0, it)
    resumed.close()
    steps, values = load_scalars(tmp_path, ["Train/mean_reward"])["Train/mean_reward"]
    np.testing.assert_array_equal(steps, np.arange(8))
    np.testing.assert_array_equal(values, [1, 1, 1, 2, 2, 2, 2, 2])


def write_run(folder: Path, values: dict[int, float], resumed_from: str | None = None) -> Path:
    """A run folder as train.py leaves it: events plus params/train.json naming the checkpoint resumed."""
    writer = SummaryWriter(log_dir=str(folder))
    for it, value in values.items():
        writer.add_scalar(TAG_MEAN_REWARD, value, it)
    writer.close()
    (folder / "params").mkdir(parents=True, exist_ok=True)
    (folder / "params" / "train.json").write_text(json.dumps({"resumed_from": resumed_from}))
    return folder


def test_run_resumed_into_a_new_folder_counts_as_one_run(tmp_path: Path) -> None:
    task = tmp_path / "logs" / "hexapod_rough"
    first = write_run(task / "2026-01-01_10-00-00_seed1", {it: 1.0 for it in range(6)})
    # train.py ran from another working directory: only the folder name of the checkpoint must match
    second = write_run(task / "2026-01-01_11-00-00_seed1", {it: 2.0 for it in range(5, 9)},
                       resumed_from="/elsewhere/logs/hexapod_rough/2026-01-01_10-00-00_seed1/model_5_interrupted.pt")
    third = write_run(task / "2026-01-01_12-00-00_seed1", {it: 3.0 for it in range(8, 10)},
                      resumed_from="logs/hexapod_rough/2026-01-01_11-00-00_seed1/model_8.pt")
    other_seed = write_run(task / "2026-01-01_10-00-00_seed2", {it: 5.0 for it in range(10)})
    assert chain_resumed_runs([third, other_seed, first, second]) == [[other_seed], [first, second, third]]
    curve = aggregate_runs([first, second, third, other_seed], [TAG_MEAN_REWARD])[TAG_MEAN_REWARD]
    assert curve.n == 2
    np.testing.assert_array_equal(curve.iterations, np.arange(10))
    joined = np.array([1.0] * 5 + [2.0] * 3 + [3.0] * 2)  # the re-logged first iteration of each resume wins
    np.testing.assert_allclose(curve.mean, (joined + 5.0) / 2)


def test_resumed_run_without_its_start_stays_a_run(tmp_path: Path) -> None:
    task = tmp_path / "hexapod_flat"
    resumed = write_run(task / "b", {5: 1.0, 6: 1.0}, resumed_from="logs/hexapod_flat/a/model_5.pt")
    same_name_elsewhere = write_run(tmp_path / "hexapod_rough" / "a", {0: 0.0})
    assert chain_resumed_runs([resumed, same_name_elsewhere]) == [[resumed], [same_name_elsewhere]]


def test_two_resumes_of_one_run_are_refused(tmp_path: Path) -> None:
    task = tmp_path / "hexapod_flat"
    start = write_run(task / "a", {0: 0.0})
    runs = [start] + [write_run(task / name, {1: 1.0}, resumed_from="logs/hexapod_flat/a/model_0.pt") for name in "bc"]
    with pytest.raises(ValueError, match="2 runs were resumed from"):
        chain_resumed_runs(runs)


def test_new_style_scalars_are_read(tmp_path: Path) -> None:
    writer = SummaryWriter(log_dir=str(tmp_path))
    for it in range(4):
        writer.add_scalar("Train/mean_reward", it * 0.5, it, new_style=True)
    writer.close()
    steps, values = load_scalars(tmp_path, ["Train/mean_reward"])["Train/mean_reward"]
    np.testing.assert_array_equal(steps, np.arange(4))
    np.testing.assert_allclose(values, np.arange(4) * 0.5)


def synthetic_series() -> dict[str, dict[str, AggregatedCurve]]:
    its = np.arange(3)
    return {
        "cpg_rl": {"A": AggregatedCurve(its, np.array([1.0, 2.0, 3.5]), np.array([0.0, 0.1, 0.2]), 3)},
        "foot_rl": {"A": AggregatedCurve(its[:2], np.array([0.5, 0.25]), np.array([0.3, 0.3]), 2)},
    }


def test_curves_csv_content_and_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "curves.csv"
    write_curves_csv(path, synthetic_series())
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["method", "tag", "iteration", "mean", "std", "n"]
    assert rows[1:] == [
        ["cpg_rl", "A", "0", "1", "0", "3"],
        ["cpg_rl", "A", "1", "2", "0.1", "3"],
        ["cpg_rl", "A", "2", "3.5", "0.2", "3"],
        ["foot_rl", "A", "0", "0.5", "0.3", "2"],
        ["foot_rl", "A", "1", "0.25", "0.3", "2"],
    ]
    back = read_curves_csv(path)
    for method, by_tag in synthetic_series().items():
        for tag, curve in by_tag.items():
            for got, want in zip(back[method][tag], curve, strict=True):
                np.testing.assert_array_equal(got, want)


def test_curves_csv_round_trips_float32_logs_exactly(tmp_path: Path) -> None:
    """TensorBoard stores float32: 9 significant digits give every such value back bit for bit as float32."""
    values = np.random.default_rng(0).normal(0.0, 1e3, 500).astype(np.float32).astype(np.float64)
    its = np.arange(values.size, dtype=np.int64)
    series = {"m": {"T": AggregatedCurve(its, values, np.abs(values) / 7.0, 1)}}
    path = tmp_path / "f32.csv"
    write_curves_csv(path, series)
    back = read_curves_csv(path)["m"]["T"]
    np.testing.assert_array_equal(back.mean.astype(np.float32), values.astype(np.float32))
    np.testing.assert_allclose(back.std, np.abs(values) / 7.0, rtol=1e-8)
    assert max(len(row) for row in path.read_text().splitlines()) < 48  # no 17-digit reprs


def assert_real_png(path: Path, min_side: int = 200) -> None:
    """A PNG of sensible size with actual drawing on it (not one flat colour)."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 5_000
    image = imread(path)
    assert min(image.shape[:2]) >= min_side
    assert float(np.var(image[..., :3])) > 0.0


def test_plot_curves_writes_png(tmp_path: Path) -> None:
    path = plot_curves(synthetic_series(), ["A", "missing"], tmp_path / "c.png", "title", "seeds: 3; card: test")
    assert_real_png(path)


def test_cli_curves_end_to_end(log_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prefix = tmp_path / "figures" / "curves"
    runs = [f"{m}={log_root}/logs/hexapod_{m}/*" for m in METHODS]
    assert main(["curves", "--runs", *runs, "--out", str(prefix), "--card", "CPU test"]) == 0
    assert_real_png(prefix.with_suffix(".png"))
    series = read_curves_csv(prefix.with_suffix(".csv"))
    assert set(series) == set(METHODS)
    assert set(series["foot_rl"]) == set(DEFAULT_TAGS)
    expected = aggregate(load_method(log_root, "foot_rl"), TAG_MEAN_REWARD)
    np.testing.assert_allclose(series["foot_rl"][TAG_MEAN_REWARD].mean, expected.mean, rtol=1e-8)  # the CSV keeps 9 significant digits
    assert series["cpg_rl"][TAG_MEAN_REWARD].iterations[0] == 1
    captured = capsys.readouterr()
    assert "cpg_rl=3" in captured.out and "CPU test" in captured.out
    assert "note: cpg_rl (3 run folders)" in captured.err and "foot_rl" not in captured.err


def test_cli_curves_custom_tags(log_root: Path, tmp_path: Path) -> None:
    prefix = tmp_path / "fps"
    main(["curves", "--runs", f"foot_rl={log_root}/logs/hexapod_foot_rl/*", "--tags", "Perf/total_fps",
          "--out", str(prefix)])
    series = read_curves_csv(prefix.with_suffix(".csv"))
    assert list(series["foot_rl"]) == ["Perf/total_fps"]


def test_cli_curves_gzip_csv_same_table_reproducible_bytes(log_root: Path, tmp_path: Path) -> None:
    """--gzip_csv writes the same table compressed, and twice the same bytes (no timestamp in the header)."""
    runs = [f"{m}={log_root}/logs/hexapod_{m}/*" for m in METHODS]
    main(["curves", "--runs", *runs, "--out", str(tmp_path / "plain")])
    for name in ("gz_a", "gz_b"):
        main(["curves", "--runs", *runs, "--out", str(tmp_path / name), "--gzip_csv"])
    packed = tmp_path / "gz_a.csv.gz"
    assert packed.read_bytes()[:2] == b"\x1f\x8b" and not (tmp_path / "gz_a.csv").exists()
    assert packed.read_bytes() == (tmp_path / "gz_b.csv.gz").read_bytes()
    assert gzip.decompress(packed.read_bytes()) == (tmp_path / "plain.csv").read_bytes()
    back, plain = read_curves_csv(packed), read_curves_csv(tmp_path / "plain.csv")
    for method in METHODS:
        np.testing.assert_array_equal(back[method][TAG_MEAN_REWARD].mean, plain[method][TAG_MEAN_REWARD].mean)


def test_cli_curves_helpful_errors(log_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "x")
    nowhere = f"{tmp_path}/no_such_logs/*"
    with pytest.raises(SystemExit) as exit_info:
        main(["curves", "--runs", f"cpg={nowhere}", "--out", out])
    assert exit_info.value.code == 2
    assert nowhere in capsys.readouterr().err

    with pytest.raises(SystemExit):
        main(["curves", "--runs", "just_a_glob", "--out", out])
    assert "METHOD=GLOB" in capsys.readouterr().err

    with pytest.raises(SystemExit):
        main(["curves", "--runs", f"cpg={log_root}/logs", "--out", out])  # a folder above the runs
    assert "none holds" in capsys.readouterr().err

    with pytest.raises(SystemExit):
        main(["curves", "--runs", f"cpg={log_root}/logs/hexapod_cpg_rl/*", "--tags", "Episode/rew_x", "--out", out])
    assert "Episode/rew_x" in capsys.readouterr().err


def test_cli_curves_pools_a_table_seed_with_logged_seeds(log_root: Path, tmp_path: Path) -> None:
    """A one-seed table row stands in for that seed's lost logs: pooled, it gives the all-logs aggregate."""
    lost = run_dir(log_root, "foot_rl", 0)
    table = tmp_path / "seed0.csv.gz"
    main(["curves", "--runs", f"foot_rl={lost}", "--out", str(tmp_path / "seed0"), "--gzip_csv"])
    kept = f"{log_root}/logs/hexapod_foot_rl/*_seed[12]"
    main(["curves", "--runs", f"foot_rl={table}#foot_rl", f"foot_rl={kept}", "--out", str(tmp_path / "pooled")])
    pooled = read_curves_csv(tmp_path / "pooled.csv")["foot_rl"]
    for tag in DEFAULT_TAGS:
        expected = aggregate(load_method(log_root, "foot_rl"), tag)
        assert pooled[tag].n == len(SEEDS)
        np.testing.assert_array_equal(pooled[tag].iterations, expected.iterations)
        np.testing.assert_allclose(pooled[tag].mean, expected.mean, rtol=1e-8)
        np.testing.assert_allclose(pooled[tag].std, expected.std, rtol=1e-6, atol=1e-9)


def test_cli_curves_table_source_errors(log_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main(["curves", "--runs", f"foot_rl={log_root}/logs/hexapod_foot_rl/*", "--out", str(tmp_path / "three")])
    three = tmp_path / "three.csv"
    cases = {
        f"foot_rl={three}#foot_rl": "mean over 3 seeds",  # a mean of seeds is not a run
        f"foot_rl={three}#cpg_rl": "it has: foot_rl",
        f"foot_rl={tmp_path}/absent.csv#foot_rl": "does not exist",
        f"foot_rl={three}#": "names no method",
    }
    for spec, message in cases.items():
        with pytest.raises(SystemExit) as exit_info:
            main(["curves", "--runs", spec, "--out", str(tmp_path / "x")])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err, spec
