"""Many plans at once (flextopp.app.batch, flextopp.app.sweep): sweeps expanded and validated
up front, one row per case whatever happens to it, the same rows serial, on a local cluster
and on a real remote Dask cluster (scheduler and two workers started here), a worker killed
mid-batch, an interrupted batch resumed.  Nothing is mocked."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import flextopp as ft
from flextopp.app import batch as fb
from flextopp.app.casefile import CaseFile, load_case_text
from flextopp.app.sweep import Sweep
from flextopp.errors import InvalidInputError
from flextopp.model.robot import example_robot_data_dir

distributed = pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

PY = sys.executable
DASK = str(Path(PY).with_name("dask"))
URDF = example_robot_data_dir() / "asr_twodof_description/urdf/TwoDofs.urdf"

#: columns that legitimately differ between two runs of the same batch
TIMES_AND_WORKER = ["solve_seconds", "wall_seconds", "worker"]

# 20 cases, small grid (N = 20): R (~0.05 s) and ED (~0.2-1 s on this busy 2-core machine)
SWEEP20 = """
[robot]
builtin = "qb-2dof"

[plan]
grid = 20

[sweep]
"robot.stiffness_scale" = [0.5, 0.75, 1, 1.5, 2]
"bounds.motor_torque" = [2.5, 3.0]
plan.method = ["r", "ed"]
"""


#: a case that takes minutes whatever the local solver: the lower bound by convex
#: relaxation of qb-2dof ED at N = 150 (1-6 min, docs/bench/global.md)
SLOW = {"robot": {"builtin": "qb-2dof"}, "plan": {"grid": 150, "bound": True}}


def cli(*args: str, cwd: Path, timeout: float = 300,
        env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", "flextopp", "batch", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _default_sigint() -> None:
    """In the child before exec: Ctrl-C's default action, so that Python installs its
    KeyboardInterrupt handler (a suite started in the background, ``cmd &`` in a shell
    without job control, passes SIGINT on ignored, and an ignored signal stays ignored
    across exec: the batch then ran to its end through the test's Ctrl-C)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def popen_cli(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([PY, "-m", "flextopp", "batch", *args], cwd=cwd, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=_default_sigint)


def same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Equal tables, times and worker aside.  Exact: the same case is the same IPOPT run
    (single-threaded, the same inputs) in any process, so T and the peaks agree to the bit."""
    a = a.drop(columns=TIMES_AND_WORKER)
    b = b.drop(columns=TIMES_AND_WORKER)
    assert list(a.columns) == list(b.columns)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def wait_for(pred, timeout: float, what: str, step: float = 0.05) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(step)


def rows_in(path: Path) -> int:
    try:
        return len(ft.read_results(path))
    except InvalidInputError:
        return 0


# ------------------------------------------------------------------ a real Dask cluster
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`dask scheduler` and two `dask worker` processes (a nanny each, one thread) on
    127.0.0.1; the scheduler re-runs a case whose worker died once, then records it."""
    logs = tmp_path_factory.mktemp("dask-logs")
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []

    def start(name: str, *argv: str) -> None:
        log = open(logs / f"{name}.log", "wb")
        procs.append(subprocess.Popen([DASK, *argv], stdout=log, stderr=subprocess.STDOUT,
                                      env=env, start_new_session=True))

    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port),
              "--no-dashboard")

        def listening() -> bool:
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0
        wait_for(listening, 60, "the scheduler", step=0.2)
        for i in range(2):
            start(f"worker{i}", "worker", address, "--nthreads", "1", "--nworkers", "1",
                  "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}")
        with distributed.Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sweep20")
    (d / "sweep.toml").write_text(SWEEP20)
    return d


@pytest.fixture(scope="module")
def serial(sweep_dir) -> pd.DataFrame:
    """The 20-case sweep through the real CLI, in-process (--workers 0): the reference."""
    r = cli("sweep.toml", "--workers", "0", "--out", "serial.parquet", "--quiet",
            cwd=sweep_dir)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    df = ft.read_results(sweep_dir / "serial.parquet")
    assert len(df) == 20 and set(df["status"]) == {"optimal"}
    assert set(df["worker"]) == {"in-process"}
    return df


# ------------------------------------------------------------------ sweeps
def test_product_and_zip_expansion_in_order():
    sw = Sweep(base={"robot": {"builtin": "qb-2dof"}},
               axes={"robot.stiffness_scale": [1, 2, 4], "plan.method": ["ic", "ed"]})
    cases = sw.expand()
    assert len(sw) == len(cases) == 6
    assert [c.swept for c in cases[:3]] == [
        {"robot.stiffness_scale": 1, "plan.method": "ic"},
        {"robot.stiffness_scale": 1, "plan.method": "ed"},
        {"robot.stiffness_scale": 2, "plan.method": "ic"}]       # the first key slowest
    assert cases[5].data == {"robot": {"builtin": "qb-2dof", "stiffness_scale": 4},
                             "plan": {"method": "ed"}}
    z = Sweep(base=sw.base, axes={"robot.stiffness_scale": [1, 2], "plan.grid": [20, 30]},
              mode="zip")
    assert [c.swept for c in z.expand()] == [
        {"robot.stiffness_scale": 1, "plan.grid": 20},
        {"robot.stiffness_scale": 2, "plan.grid": 30}]


def test_quoted_and_sub_table_sweep_keys_are_the_same(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text("[robot]\nbuiltin = 'qb-2dof'\n[sweep]\n\"plan.method\" = ['r', 'ed']\n"
                 "\"bounds.motor_torque\" = [2, 3]\n")
    b = tmp_path / "b.toml"
    b.write_text("[robot]\nbuiltin = 'qb-2dof'\n[sweep]\nplan.method = ['r', 'ed']\n"
                 "[sweep.bounds]\nmotor_torque = [2, 3]\n")
    assert ft.expand_sweep(a) == ft.expand_sweep(b)
    assert len(ft.expand_sweep(a)) == 4
    # and the ids are the same: they depend on the cases, not on how the sweep was written
    assert fb.prepare(str(a)).ids == fb.prepare(str(b)).ids


@pytest.mark.parametrize("sweep,where,fragment,value", [
    # a value the schema rejects: the sweep key, its line and the value
    ("\"robot.stiffness_scale\" = [1, -2]", 'sweep."robot.stiffness_scale" (line 5)',
     "case 2 of 2 is invalid: robot.stiffness_scale: a scale must be a finite number > 0",
     "-2"),
    ("\"plan.method\" = ['ed', 'fast']", 'sweep."plan.method" (line 5)', "unknown method",
     "'fast'"),
    ("\"path.type\" = ['builtin', 'wavy']", 'sweep."path.type" (line 5)',
     "unknown path type", "'wavy'"),
    # a key the swept value makes necessary: blamed on the swept key of that table
    ("\"path.type\" = ['straight']", 'sweep."path.type" (line 5)',
     "case 1 of 1 is invalid: path.start: required with path.type = 'straight'", "'straight'"),
    ("\"plan.gird\" = [10, 20]", 'sweep."plan.gird" (line 5)', "did you mean 'grid'?",
     "10"),
    # the sweep table itself
    ("\"plan.grid\" = 20", 'sweep."plan.grid" (line 5)', "expected a list of values",
     "20"),
    ("\"plan.grid\" = []", 'sweep."plan.grid" (line 5)', "needs at least one value", None),
    ("grid = [20, 30]", "sweep.grid (line 5)", "a sweep key is a dotted case key", None),
    ("mode = 'zip'\n\"plan.grid\" = [20, 30]\n\"plan.method\" = ['r']",
     'sweep."plan.method" (line 7)', "mode = 'zip' needs lists of equal length", None),
    ("mode = 'random'\n\"plan.grid\" = [20]", "sweep.mode (line 5)", "use 'product'",
     "'random'"),
])
def test_invalid_sweeps_name_the_key_its_line_and_value(tmp_path, sweep, where, fragment,
                                                         value):
    f = tmp_path / "s.toml"
    f.write_text(f"[robot]\nbuiltin = 'qb-2dof'\n\n[sweep]\n{sweep}\n")
    with pytest.raises(InvalidInputError) as info:
        ft.expand_sweep(f)
    msg = str(info.value)
    assert msg.startswith(where + ":"), msg
    assert fragment in msg, msg
    if value is not None:
        assert msg.endswith(f"[got {value}]"), msg


def test_cli_rejects_an_invalid_sweep_before_anything_runs(tmp_path):
    (tmp_path / "s.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ngrid = 20\n"
                                     "[sweep]\n\"path.type\" = ['builtin', 'wavy']\n")
    r = cli("s.toml", "--workers", "0", cwd=tmp_path)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith('flextopp: error: sweep."path.type" (line 6): case 2 of 2'), err
    assert err.endswith("[got 'wavy']"), err
    assert not (tmp_path / "results.parquet").exists()          # nothing ran, nothing written


def test_ids_are_stable_and_derived_from_the_content(tmp_path):
    sw = Sweep(base={"robot": {"builtin": "qb-2dof"}, "output": {"csv": "x.csv"}},
               axes={"robot.stiffness_scale": [1, 2]})
    ids = fb.prepare(sw).ids
    assert ids == fb.prepare(sw).ids                     # stable
    assert len(set(ids)) == 2
    # the same case as a plain table: the same id (the outputs do not count)
    assert fb.prepare({"robot": {"builtin": "qb-2dof", "stiffness_scale": 2}}).ids == ids[1:]
    # a case given twice gets a second id; extending a sweep keeps the ids already there
    assert fb.prepare([sw, sw]).ids == ids + tuple(f"{i}-2" for i in ids)
    longer = Sweep(base=sw.base, axes={"robot.stiffness_scale": [0.5, 1, 2]})
    assert fb.prepare(longer).ids[1:] == ids


# ------------------------------------------------------------------ the new case-file keys
def test_stiffness_and_motor_inertia_scale_in_case_files(tmp_path):
    c = load_case_text("[robot]\nbuiltin = 'qb-2dof'\nstiffness_scale = 2\n"
                       "motor_inertia_scale = [1, 0.5]\n")
    ref = ft.load_case("qb-2dof").robot
    np.testing.assert_array_equal(c.robot.stiffness, 2 * ref.stiffness)
    np.testing.assert_array_equal(c.robot.motor_inertia, ref.motor_inertia * [1, 0.5])
    c = load_case_text(f"[robot]\nurdf = '{URDF}'\nstiffness = [3, 2]\nmotor_inertia = 0.02\n"
                       "stiffness_scale = 0.5\n[path]\ntype = 'straight'\nstart = [0, 0]\n"
                       "end = [1, 1]\n")
    np.testing.assert_array_equal(c.robot.stiffness, [1.5, 1.0])
    for text, where, fragment in [
        ("stiffness_scale = 0", "robot.stiffness_scale (line 3)", "finite number > 0"),
        ("stiffness_scale = [1, 1, 1]", "robot.stiffness_scale (line 3)", "expected 2 values"),
        ("motor_inertia_scale = 'big'", "robot.motor_inertia_scale (line 3)",
         "expected numbers"),
        ("stiffness = [1, 2]", "robot.stiffness (line 3)", "robot.stiffness_scale")]:
        with pytest.raises(InvalidInputError) as info:
            load_case_text(f"[robot]\nbuiltin = 'qb-2dof'\n{text}\n")
        assert str(info.value).startswith(where) and fragment in str(info.value)


# ------------------------------------------------------------------ boundary states
def test_a_sweep_of_the_start_speed_plans_from_each_start(tmp_path):
    """[start]/[end] reach the plan, their values are columns, and start.s_dot, end.s_dot
    are sweep keys validated like the others (in-process: the cluster path is the same
    run_case, covered above)."""
    base = {"robot": {"builtin": "qb-2dof"}, "end": {"s_dot": 0.5},
            "plan": {"method": "r", "grid": 40, "accuracy": False}}
    sw = Sweep(base=base, axes={"start.s_dot": [0.0, 1.0, 1.5]})
    out = tmp_path / "s.parquet"
    df = ft.plan_many(sw, workers=0, out=out)
    assert set(df["status"]) == {"optimal"}
    assert df["start.s_dot"].tolist() == df["start_s_dot"].tolist() == [0.0, 1.0, 1.5]
    assert set(df["end_s_dot"]) == {0.5} and set(df["start_s_ddot"]) == {0.0}
    c = ft.load_case("qb-2dof")
    for v, T in zip((0.0, 1.0, 1.5), df["T"]):
        p = ft.plan(c.robot, c.path, c.bounds, "r", start=ft.PathState(v),
                    end=ft.PathState(0.5), options=ft.PlanOptions(grid=40, accuracy=False))
        # the same NLP from the same start with the same solver: equal to round-off (the
        # robot is built by the case file here, by load_case there: the same model)
        assert T == pytest.approx(p.duration, rel=1e-12), v
    # a faster start is faster: the independent sanity of the passing-through (a rest start,
    # as the batch planned it before, would give the same T in every row)
    assert df["T"][0] > df["T"][1] > df["T"][2]
    same_rows(df, ft.read_results(out))
    # a plain table with [start] (no sweep) too
    one = ft.plan_many({**base, "start": {"s_dot": 1.0}}, workers=0)
    assert one["T"][0] == df["T"][1] and one["start_s_dot"][0] == 1.0
    # a swept state that plan() would refuse (s_dot = 0 with s_ddot != 0 is not rest) stops
    # the batch before anything runs, naming the sweep key and the case
    bad = Sweep(base={**base, "start": {"s_ddot": 2.0}}, axes={"start.s_dot": [1.0, 0.0]})
    with pytest.raises(InvalidInputError) as info:
        fb.prepare(bad)
    msg = str(info.value)
    assert msg.startswith('sweep."start.s_dot": case 2 of 2 is invalid: start.s_ddot'), msg
    with pytest.raises(InvalidInputError) as info:      # and a negative speed by the schema
        fb.prepare(Sweep(base=base, axes={"end.s_dot": [-1.0]}))
    assert str(info.value).startswith('sweep."end.s_dot": case 1 of 1 is invalid')


# ------------------------------------------------------------------ in-process and local
def test_plan_many_in_process_and_on_a_local_cluster_give_the_same_rows(tmp_path):
    # every input form: a CaseFile (sent whole), a case-file table, a file, a Sweep
    built = dataclasses.replace(CaseFile.from_builtin("qb-2dof"), method=ft.Method.R,
                                options=ft.PlanOptions(grid=20))
    f = tmp_path / "case.toml"
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'r'\ngrid = 16\n")
    sw = Sweep(base={"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 20}},
               axes={"robot.motor_inertia_scale": [0.5, 2.0]})
    cases = [built, {"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 12}},
             str(f), sw]
    out = tmp_path / "r.parquet"
    serial = ft.plan_many(cases, workers=0, out=out, trajectories=tmp_path / "traj")
    assert list(serial["index"]) == list(range(5))
    assert list(serial["grid"]) == [20, 12, 16, 20, 20]
    assert list(serial["source"]) == ["", "", str(f), "", ""]
    assert set(serial["status"]) == {"optimal"}
    assert serial["robot.motor_inertia_scale"].tolist()[3:] == [0.5, 2.0]
    assert np.isnan(serial["robot.motor_inertia_scale"].tolist()[0])
    same_rows(serial, ft.read_results(out))
    npz = np.load(tmp_path / "traj" / serial["trajectory"][0])
    # the last sample is at T, up to the 1 kHz grid (a sample period)
    assert npz["t"][-1] == pytest.approx(serial["T"][0], abs=1e-3)
    local = ft.plan_many(cases, workers=2, trajectories=tmp_path / "traj2")
    same_rows(serial, local)
    for name in local["trajectory"]:                 # written by the workers, the same
        np.testing.assert_array_equal(np.load(tmp_path / "traj" / name)["tau_m_1"],
                                      np.load(tmp_path / "traj2" / name)["tau_m_1"])
    assert all(w.startswith("tcp://127.0.0.1:") for w in local["worker"])


def test_failures_are_rows_and_time_limit_stops_a_case(tmp_path):
    cases = [
        {"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 20}},
        # an invalid path only the built robot reveals: a row, not a dead batch
        {"robot": {"builtin": "qb-2dof"}, "path": {"type": "straight", "start": [0.1, 0.1],
                                                   "end": [0.1, 0.1]}},
        # a motor-torque bound below the static gravity torque of J1 (0.66 N*m at s = 0)
        {"robot": {"builtin": "qb-2dof-vertical"}, "bounds": {"motor_torque": 0.5},
         "plan": {"grid": 20}},
        # the lower bound by convex relaxation at N = 150 takes minutes (docs/bench/
        # global.md): far past the limit of 3 s, which the R case (< 0.5 s, also in a fresh
        # child process) meets with a wide margin
        SLOW,
        {"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 20}},
    ]
    df = ft.plan_many(cases, workers=0, time_limit=3.0)
    assert list(df["status"]) == ["optimal", "invalid_input", "infeasible", "time_limit",
                                  "optimal"]
    assert df["error_type"][1] == "PathError" and "coincide" in df["error_message"][1]
    assert "motor_torque of joint J1" in df["error_message"][2]
    assert df["error_type"][3] == "TimeoutError"
    # stopped at the limit; the margin is the kill and the wait for the child (< 1 s here,
    # 7 s allowed on a busy machine)
    assert 3.0 <= df["wall_seconds"][3] < 10
    assert df["T"][0] == df["T"][4] and np.isnan(df["T"][1:4]).all()


def test_resume_refuses_the_output_of_another_batch(tmp_path, sweep_dir, serial):
    (tmp_path / "other.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ngrid = 12\n"
                                         "method = 'r'\n")
    r = cli("other.toml", "--workers", "0", "--out", str(sweep_dir / "serial.parquet"),
            cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "holds 20 rows that are not cases of this batch" in r.stderr
    assert len(ft.read_results(sweep_dir / "serial.parquet")) == 20   # left alone


@pytest.mark.parametrize("args,fragment", [
    (("--out", "folder"), "out: must be a file"),
    (("--trajectories", "case.toml"), "trajectories: must be a folder"),
    (("--workers", "-1"), "workers: must be an integer >= 0"),
    (("--time-limit", "0"), "--time-limit: must be a positive number of seconds"),
    ((), None),            # no CASES at all (the case file below is not passed)
])
def test_cli_checks_its_arguments_before_anything_runs(tmp_path, args, fragment):
    (tmp_path / "folder").mkdir()
    (tmp_path / "case.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n")
    r = cli(*(("case.toml",) if args else ()), *args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert err.startswith("flextopp: error:") and "Traceback" not in err, err
    assert (fragment or "give case files, or --sweep") in err, err
    assert not (tmp_path / "results.parquet").exists()


# ------------------------------------------------------------------ the remote cluster
def test_remote_cluster_gives_the_rows_of_the_serial_run(cluster, sweep_dir, serial):
    r = cli("sweep.toml", "--scheduler", cluster, "--out", "remote.parquet", "--plot",
            "fig.png", cwd=sweep_dir)
    assert r.returncode == 0, r.stderr
    assert "20 cases (20 planned now, 0 from remote.parquet): 20 optimal" in r.stdout
    remote = ft.read_results(sweep_dir / "remote.parquet")
    same_rows(serial, remote)
    with distributed.Client(cluster) as c:
        workers = set(c.scheduler_info()["workers"])
    assert set(remote["worker"]) <= workers
    png = (sweep_dir / "fig.png").read_bytes()
    # three empty panels of this size are ~23 kB, the drawn sweep ~70 kB
    assert png[:4] == b"\x89PNG" and len(png) > 40_000


def test_failure_injection_on_the_cluster(cluster, tmp_path):
    # one batch through --scheduler: optimal, an invalid path, an infeasible case and a
    # case past the time limit (its child process inside the Dask worker is stopped)
    (tmp_path / "good.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'r'\n"
                                        "grid = 20\n")
    (tmp_path / "path.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[path]\n"
                                        "type = 'straight'\nstart = [0, 0, 0]\n"
                                        "end = [1, 1, 1]\n")
    (tmp_path / "infeasible.toml").write_text("[robot]\nbuiltin = 'qb-2dof-vertical'\n"
                                              "[bounds]\nmotor_torque = 0.5\n[plan]\n"
                                              "grid = 20\n")
    (tmp_path / "slow.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ngrid = 150\n"
                                        "bound = true\n")           # SLOW, see above
    r = cli("good.toml", "path.toml", "infeasible.toml", "slow.toml", "--scheduler", cluster,
            "--time-limit", "3", cwd=tmp_path)
    assert r.returncode == fb.EXIT_NOT_ALL_OPTIMAL, r.stderr
    assert "Traceback" not in r.stderr
    df = ft.read_results(tmp_path / "results.parquet")
    assert list(df["status"]) == ["optimal", "invalid_input", "infeasible", "time_limit"]
    assert "the path has 3 joints, the robot 2" in df["error_message"][1]
    assert list(df["source"]) == ["good.toml", "path.toml", "infeasible.toml", "slow.toml"]


@pytest.mark.slow
def test_the_time_limit_does_not_count_compiling_the_kernels(tmp_path):
    # a fresh install: numba's cache is empty, so the planning child compiles the banded
    # solver's kernels (16 s here) before its first case; a 3 s limit is the case's alone
    (tmp_path / "good.toml").write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'r'\n"
                                        "grid = 20\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    r = cli("good.toml", "--time-limit", "3", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    df = ft.read_results(tmp_path / "results.parquet")
    assert list(df["status"]) == ["optimal"]
    assert any((tmp_path / "numba-cache").rglob("*.nbi"))       # it did compile afresh


def test_a_worker_killed_mid_batch(cluster, sweep_dir, serial):
    with distributed.Client(cluster) as c:
        pids = c.run(os.getpid)                      # worker address -> its process
        proc = popen_cli("sweep.toml", "--scheduler", cluster, "--out", "killed.parquet",
                         cwd=sweep_dir)
        busy: list[str] = []

        def planning() -> bool:
            busy[:] = [w for w, keys in c.processing().items()
                       if any(str(k).startswith("flextopp-case-") for k in keys)]
            return bool(busy)
        wait_for(planning, 60, "a case on a worker")
        os.kill(pids[busy[0]], signal.SIGKILL)       # inside its first case (or imports)
        assert proc.poll() is None                   # mid-batch
        out, err = proc.communicate(timeout=240)
        c.wait_for_workers(2, timeout=120)           # the nanny restarts it (next tests)
    assert proc.returncode in (0, fb.EXIT_NOT_ALL_OPTIMAL), err
    assert "Traceback" not in err
    df = ft.read_results(sweep_dir / "killed.parquet")
    assert len(df) == 20 and set(df["status"]) <= {"optimal", "worker_lost"}
    ok = df["status"] == "optimal"
    # re-run elsewhere, the killed case gives the serial run's row
    same_rows(serial[ok].reset_index(drop=True), df[ok].reset_index(drop=True))


@pytest.mark.slow      # (31 s: three runs of the real command line, one interrupted, one killed)
def test_an_interrupted_batch_resumes_to_the_same_table(sweep_dir, serial):
    out = sweep_dir / "interrupted.parquet"
    # the output rewritten every 0.1 s: rows show up while the batch runs, however fast
    # the planner is
    args = ("sweep.toml", "--workers", "0", "--out", out.name, "--flush-seconds", "0.1")
    # Ctrl-C once some rows are written: exit 130, a valid table of what finished
    proc = popen_cli(*args, cwd=sweep_dir)
    wait_for(lambda: rows_in(out) >= 1, 120, "the first rows")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == fb.EXIT_INTERRUPTED, err
    assert "Traceback" not in err and "run the same command to resume" in err
    first = rows_in(out)
    assert 1 <= first < 20
    # a crash (SIGKILL, nothing flushed at the end) after more rows: still a valid table
    proc = popen_cli(*args, cwd=sweep_dir)
    wait_for(lambda: rows_in(out) > first, 120, "more rows")
    proc.kill()
    proc.communicate(timeout=60)
    second = rows_in(out)
    assert first < second <= 20
    r = cli(*args, cwd=sweep_dir)
    assert r.returncode == 0, r.stderr
    assert f"({20 - second} planned now, {second} from {out.name})" in r.stdout
    same_rows(serial, ft.read_results(out))


def test_plot_sweep_draws_t_and_peaks(tmp_path, serial):
    from flextopp.io.plots import plot_sweep
    png = tmp_path / "sweep.png"
    plot_sweep(serial, png, by=["method", "bounds.motor_torque"])
    # three empty panels of this size are ~23 kB, the drawn sweep ~70 kB
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 40_000
