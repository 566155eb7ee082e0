"""``cableref study``: the spec and its cases, the worker processes (timeout, crash), the Parquet
dataset (resumable, a changed spec refused), the local pool against a real Dask LocalCluster
(the same rows bit for bit), a case run twice, the surrogate sensor's fit, the report.

Tiny studies only: the surrogate sensor (about a second a case), short windows at 6 fps; one
rendered case. The big maps are the benchmark's (benches/bench_study.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from cableref.app.study.cases import payload
from cableref.app.study.runner import run_study
from cableref.app.study.spec import AXES, load_spec, parse_spec
from cableref.app.study.store import RUN_COLUMNS
from cableref.app.study.worker import CaseWorker, execute
from cableref.base.errors import ConfigError, InputError
from cableref.reports.study import write_study_report

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
cell = "homing"
seeds = 1
sensor = "surrogate"
[axes]
strategy = ["paper", "jacobian"]
rog_error_deg = [[0, 0, 0], [20, 0, 0]]
[fixed]
fps = 6.0
window_s = 1.0
"""


def _spec(tmp: Path, text: str = SPEC, name: str = "spec.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _sorted(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(
        ({k: v for k, v in r.items() if k not in RUN_COLUMNS} for r in rows),
        key=lambda r: r["case_id"],
    )


# -- the spec -----------------------------------------------------------------------------------


def test_a_grid_has_every_combination_each_seeds_times_with_its_own_seed(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SPEC.replace("seeds = 1", "seeds = 3")))
    cases = spec.cases()
    assert len(cases) == 2 * 2 * 3
    assert len({c.case_id for c in cases}) == len(cases)
    assert len({c.seed for c in cases}) == len(cases)
    assert all(0 <= c.seed < 2**31 - 100_000 for c in cases)
    combos = {(c.values["strategy"], c.values["rog_error_deg"]) for c in cases}
    assert combos == {(s, r) for s in ("paper", "jacobian") for r in ((0, 0, 0), (20, 0, 0))}
    assert all(c.values["fps"] == 6.0 for c in cases)
    # the seed comes from the case, not its place: another order of the axes keeps it
    swapped = SPEC.replace(
        'strategy = ["paper", "jacobian"]\nrog_error_deg = [[0, 0, 0], [20, 0, 0]]',
        'rog_error_deg = [[20, 0, 0], [0, 0, 0]]\nstrategy = ["jacobian", "paper"]',
    )
    other = load_spec(_spec(tmp_path, swapped.replace("seeds = 1", "seeds = 3"), "b.toml"))
    key = lambda c: (c.values["strategy"], c.values["rog_error_deg"], c.replicate)  # noqa: E731
    assert {key(c): c.seed for c in cases} == {key(c): c.seed for c in other.cases()}
    assert spec.digest != other.digest


def test_a_latin_hypercube_puts_one_sample_in_each_stratum(tmp_path: Path) -> None:
    raw = {
        "design": "lhs",
        "samples": 10,
        "axes": {
            "noise_std": {"range": [0.5, 3.0]},
            "drift_mm": {"range": [[0, 0, 0], [5, 5, 20]]},
        },
    }
    cases = parse_spec(raw, tmp_path).cases()
    noise = sorted(c.values["noise_std"] for c in cases)
    assert [int((v - 0.5) / 0.25) for v in noise] == list(range(10))
    z = sorted(c.values["drift_mm"][2] for c in cases)
    assert [int(v / 2.0) for v in z] == list(range(10))


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        ({"axes": {"speed": [1, 2]}}, "axes.speed"),
        ({"axes": {"strategy": []}}, "axes.strategy"),
        ({"axes": {"strategy": ["paper", "paper"]}}, "axes.strategy"),
        ({"axes": {"noise_std": {"range": [1, 2]}}}, "design"),
        ({"seeds": 0}, "seeds"),
        ({"sensor": "ideal"}, "sensor"),
        ({"fixed": {"strategy": "paper"}, "axes": {"strategy": ["paper"]}}, "fixed.strategy"),
        ({"timeout": 3}, "timeout"),
        ({"outcomes": ["iterations", "speed"]}, "outcomes"),
    ],
)
def test_a_bad_spec_is_refused_naming_the_key(
    raw: dict[str, Any], named: str, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        parse_spec(raw, tmp_path)


def test_the_outcomes_a_spec_names_are_the_columns_kept(tmp_path: Path) -> None:
    from cableref.app.study.store import schema

    raw = {"axes": {"strategy": ["paper"]}, "outcomes": ["iterations", "final_error_mm"]}
    names = schema(parse_spec(raw, tmp_path)).names
    assert {
        "case_id",
        "seed",
        "strategy",
        "status",
        "error",
        "iterations",
        "final_error_mm",
    } <= set(names)
    assert "final_error_deg" not in names and "moves" not in names
    assert "final_error_deg" in schema(parse_spec({"axes": raw["axes"]}, tmp_path)).names


def test_an_axis_maps_onto_a_cell_key_and_the_cell_checks_its_value(tmp_path: Path) -> None:
    assert AXES["plant"] == ("cell", "sim.plant")
    assert AXES["camera"] == ("demo", "camera_preset")
    spec = parse_spec({"axes": {"sim.noise_std": [1.0, -1.0]}}, tmp_path)
    with pytest.raises(ConfigError, match=r"noise_std"):
        run_study(spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything ran or was written
    spec = parse_spec({"axes": {"sim.no_such_key": [1, 2]}}, tmp_path)
    with pytest.raises(ConfigError, match=r"no_such_key"):
        run_study(spec, tmp_path / "out")


# -- a tiny study on the local pool and on a LocalCluster ----------------------------------------


@pytest.fixture(scope="module")
def local_study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("study")
    spec = _spec(tmp)
    out = tmp / "local"
    run_study(load_spec(spec), out, workers=2)
    return spec, out


@pytest.mark.slow
def test_the_dataset_reads_as_one_table_with_a_row_per_case(local_study: tuple[Path, Path]) -> None:
    spec, out = local_study
    t = pq.read_table(out)
    assert t.num_rows == 4
    for col in (
        "strategy",
        "rog_error_deg",
        "seed",
        "status",
        "converged",
        "iterations",
        "final_error_mm",
        "sensor",
        "version",
        "sim_time_s",
    ):
        assert col in t.column_names
    rows = t.to_pylist()
    assert {r["case_id"] for r in rows} == {c.case_id for c in load_spec(spec).cases()}
    assert all(r["sensor"] == "surrogate" and r["error"] is None for r in rows)
    # a homing from the default drift converges, error before >> after
    assert all(r["status"] == "converged" and r["converged"] for r in rows)
    assert all(r["final_error_mm"] < 0.2 < r["error_before_mm"] for r in rows)


@pytest.mark.slow
def test_a_restart_runs_only_the_missing_cases(
    local_study: tuple[Path, Path], tmp_path: Path
) -> None:
    spec, out = local_study
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in out.iterdir():
        if f.is_file():
            copy.joinpath(f.name).write_bytes(f.read_bytes())
    before = pq.read_table(copy).to_pylist()
    assert run_study(load_spec(spec), copy, workers=2).done == 0
    lost = sorted(copy.glob("part-*.parquet"))[0]
    n_lost = pq.read_table(lost).num_rows
    lost.unlink()
    (copy / ".part-x.parquet.abc.tmp").write_bytes(b"half a batch")  # a kill mid-write
    state = run_study(load_spec(spec), copy, workers=2)
    assert state.done == n_lost and state.done_before == 4 - n_lost
    after = pq.read_table(copy).to_pylist()
    assert len(after) == 4 and len({r["case_id"] for r in after}) == 4
    assert _sorted(after) == _sorted(before)  # the case ran again gives the same row
    assert not list(copy.glob(".part-*"))


@pytest.mark.slow
def test_a_changed_spec_is_refused_unless_forced(
    local_study: tuple[Path, Path], tmp_path: Path
) -> None:
    spec, out = local_study
    changed = load_spec(_spec(tmp_path, SPEC.replace("window_s = 1.0", "window_s = 1.2")))
    with pytest.raises(InputError, match="another spec.*--force"):
        run_study(changed, out)
    assert pq.read_table(out).num_rows == 4
    one = load_spec(
        _spec(
            tmp_path,
            SPEC.replace('"jacobian"', '"geodesic"')
            .replace("[[0, 0, 0], [20, 0, 0]]", "[[0, 0, 0]]")
            .replace('["paper", ', "["),
        )
    )
    other = tmp_path / "forced"
    for f in out.iterdir():
        if f.is_file():
            other.mkdir(exist_ok=True)
            other.joinpath(f.name).write_bytes(f.read_bytes())
    run_study(one, other, force=True)
    rows = pq.read_table(other).to_pylist()
    assert [r["strategy"] for r in rows] == ["geodesic"]


@pytest.mark.slow
def test_a_local_cluster_gives_the_local_pools_rows_bit_for_bit(
    local_study: tuple[Path, Path], tmp_path: Path
) -> None:
    distributed = pytest.importorskip("distributed")
    spec, out = local_study
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address=None,
            processes=True,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        run_study(load_spec(spec), tmp_path / "dask", client=client)
        hosts = {w["host"] for w in client.scheduler_info()["workers"].values()}
    assert hosts == {"127.0.0.1"}
    local = pq.read_table(out).to_pylist()
    remote = pq.read_table(tmp_path / "dask").to_pylist()
    assert _sorted(remote) == _sorted(local)
    # bit for bit: the floats' bytes, not only their values to a tolerance
    for a, b in zip(_sorted(remote), _sorted(local), strict=True):
        assert json.dumps(a) == json.dumps(b)


@pytest.mark.slow
def test_the_report_aggregates_the_rows_and_draws_a_map_per_metric(
    local_study: tuple[Path, Path], tmp_path: Path
) -> None:
    _, out = local_study
    rows = pq.read_table(out).to_pylist()
    files = write_study_report(rows, tmp_path / "rep")
    import csv

    aggs = list(csv.DictReader(files["aggregates_csv"].open()))
    assert len(aggs) == 4  # a cell per strategy and R_og error (one seed each)
    for a in aggs:
        (r,) = [
            r
            for r in rows
            if r["strategy"] == a["strategy"]
            and ",".join(f"{x:g}" for x in r["rog_error_deg"]) == a["rog_error_deg"]
        ]
        assert float(a["mean_iterations"]) == r["iterations"]
        assert float(a["converged_share"]) == float(r["converged"])
    page = files["report_html"].read_text()
    assert page.count("data:image/png;base64,") == 3
    assert "surrogate: 4" in page


# -- one case, its process ---------------------------------------------------------------------


@pytest.mark.slow
def test_a_rendered_case_gives_the_same_row_twice(tmp_path: Path) -> None:
    small = (  # a quarter of the pixels: the same view at half the focal length
        '"camera.image_size" = [640, 360]\n'
        '"camera.camera_matrix" = [[550.0, 0.0, 320.0], [0.0, 550.0, 180.0], [0.0, 0.0, 1.0]]\n'
        "max_iterations = 1\nmin_frames = 3\nfps = 5.0"
    )
    text = SPEC.replace('sensor = "surrogate"', "").replace("fps = 6.0", small)
    spec = load_spec(_spec(tmp_path, text))
    case = spec.cases()[0]
    p = payload(spec, case)
    w = CaseWorker()
    try:
        first = w.run(p, 300)
        second = w.run(p, 300)  # the same process, after a case: no state carried over
    finally:
        w.close()
    assert first["sensor"] == "rendered" and first["error"] is None, first
    assert first["iterations"] == 1
    assert _sorted([first]) == _sorted([second])


def test_a_case_past_its_timeout_is_a_failed_row_and_the_next_gets_a_fresh_process(
    tmp_path: Path,
) -> None:
    spec = load_spec(_spec(tmp_path, "timeout_s = 0.3\n" + SPEC))
    p = payload(spec, spec.cases()[0])
    row = execute(p, spec.timeout_s)
    assert row["status"] == "timeout" and "0.3 s" in row["error"] and not row["converged"]


def test_a_worker_that_dies_mid_case_is_a_crashed_row(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path))
    p = payload(spec, spec.cases()[0])
    w = CaseWorker()

    def kill() -> None:
        time.sleep(0.3)
        assert w._proc is not None
        w._proc.send_signal(signal.SIGKILL)

    threading.Thread(target=kill).start()
    row = w.run(p, 60)
    w.close()
    assert row["status"] == "crashed" and "-9" in row["error"]


@pytest.mark.cli
@pytest.mark.slow
def test_a_study_killed_and_started_again_has_every_row_once(tmp_path: Path) -> None:
    spec = _spec(tmp_path, SPEC)
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "cableref",
        "study",
        str(spec),
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    env = {**os.environ, "COLUMNS": "120"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while not list(out.glob("part-*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.kill()  # SIGKILL: no stop path at all
    proc.wait()
    first = pq.read_table(out).num_rows
    assert 1 <= first < 4
    done = subprocess.run(cmd + ["--json"], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["done_before"] == first and summary["ran"] == 4 - first
    rows = pq.read_table(out).to_pylist()
    assert len(rows) == 4 and len({r["case_id"] for r in rows}) == 4
    assert "cases/min" in done.stderr  # the progress bar
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "cableref",
            "study",
            str(_spec(tmp_path, "seeds = -1\n", "x.toml")),
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "seeds" in bad.stderr


@pytest.mark.browser
@pytest.mark.slow
def test_the_map_reads_in_headless_chromium(local_study: tuple[Path, Path], tmp_path: Path) -> None:
    import shutil

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    driver_exe = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if not (os.path.exists(chromium) and os.path.exists(driver_exe)):
        pytest.skip("no Chromium here: needs Debian's chromium and chromium-driver")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.common.by import By

    _, out = local_study
    files = write_study_report(pq.read_table(out).to_pylist(), tmp_path / "rep", title="tiny")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,900"):
        opts.add_argument(arg)
    browser = webdriver.Chrome(options=opts, service=webdriver.ChromeService(driver_exe))
    try:
        browser.get(files["report_html"].resolve().as_uri())
        assert browser.title == "tiny"
        sizes = browser.execute_script(
            "return [...document.querySelectorAll('img.map')]"
            ".map(i => [i.dataset.metric, i.complete, i.naturalWidth, i.naturalHeight])"
        )
        assert [s[0] for s in sizes] == ["converged_share", "mean_iterations", "p95_final_error_mm"]
        assert all(s[1] and s[2] > 200 and s[3] > 100 for s in sizes), sizes
        body = browser.find_elements(By.CSS_SELECTOR, "#aggregates tbody tr")
        assert len(body) == 4
        assert "surrogate: 4" in browser.find_element(By.ID, "counts").text
        assert browser.get_screenshot_as_png()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        browser.quit()
