"""Experiment machinery: protocols, the sweep folder, statistics, resumable
sweeps (killed with SIGKILL half-way), failures, Ray, and sweep -> report."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import pytest

import spikemap
from spikemap.experiments.executors import LocalExecutor
from spikemap.experiments.protocol import load_protocol, parse_protocol
from spikemap.experiments.stats import compare, mean_ci
from spikemap.experiments.store import RunStore, SweepLockedError, finished_runs
from spikemap.experiments.sweep import plan, sweep
from spikemap.runfiles import RunFileError

REPO = Path(__file__).resolve().parents[2]
PROTOCOLS = REPO / "protocols"


def tiny(name="m", lrs=(3e-4,), seeds=(0,), **eval_):
    """A protocol of fast MarsExplorer runs (mapper none, 128 steps)."""
    return {"name": name, "experiment": [{
        "name": "mars", "env": "mars", "levels": [1], "mappers": ["none"], "gammas": [0.99],
        "lrs": list(lrs), "seeds": list(seeds), "steps": 128, "n_steps": 64, "n_epochs": 1,
        "eval": {"layouts": 1, "random_baseline": False, "render": False, **eval_},
    }]}


def write_protocol(path: Path, data: dict) -> Path:
    def value(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()

    lines = [f"name = {value(data['name'])}"]
    for e in data["experiment"]:
        lines.append("[[experiment]]")
        lines += [f"{k} = {value(v)}" for k, v in e.items() if k != "eval"]
        lines.append("[experiment.eval]")
        lines += [f"{k} = {value(v)}" for k, v in e["eval"].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


# -- protocols ---------------------------------------------------------------------


def test_the_paper_protocol_expands_to_its_grid() -> None:
    p = load_protocol(PROTOCOLS / "mars_full.toml")
    runs = p.runs()
    train = [r for r in runs if r.kind == "train"]
    # 3 levels x 3 mappers x 9 configs, plus spiking x 9 at level 1.
    assert len(train) == 3 * 3 * 9 + 9
    assert len({r.path for r in runs}) == len(runs)
    assert sum(r.kind == "random" for r in runs) == 3
    assert {(r.gamma, r.lr) for r in train} == {(g, lr) for g in (0.95, 0.99, 0.999)
                                               for lr in (3e-4, 1.98e-4, 9.9e-5)}
    assert all(r.eval_episodes == 25 and r.eval_seed == 1000 and r.steps == 100_000 for r in train)
    assert "mars/mars-l10-bhm-g0.999-lr9.90e-05-s0" in {r.path for r in runs}


def test_race_car_protocols_expand_multi_map_and_all_tracks(tmp_path) -> None:
    for name in ("austria", "berlin", "treitlstrasse", "gbr", "monza"):
        (tmp_path / f"{name}.yaml").write_text("")
    p = load_protocol(PROTOCOLS / "racecar_reduced.toml", tracks_dir=str(tmp_path))
    assert p.skipped() == {}
    multi = [r for r in p.runs() if r.experiment == "racecar-multimap" and r.kind == "train"]
    assert len(multi) == 9 and multi[0].track == "austria,berlin,treitlstrasse"
    assert multi[0].eval_tracks == ("austria", "berlin", "treitlstrasse", "gbr", "monza")
    assert multi[0].name == "racecar-austria+berlin+treitlstrasse-none-g0.99-lr3.00e-04-s0"
    assert multi[0].train_config("x").tracks() == ["austria", "berlin", "treitlstrasse"]
    single = [r for r in p.runs() if r.experiment == "racecar-single" and r.kind == "train"]
    assert {r.eval_tracks for r in single} == {("austria",)}


def test_missing_tracks_skip_their_experiments_cleanly(tmp_path) -> None:
    p = load_protocol(PROTOCOLS / "racecar_reduced.toml", tracks_dir=str(tmp_path / "none"))
    assert set(p.skipped()) == {"racecar-single", "racecar-multimap"}
    assert p.runs() == []


@pytest.mark.parametrize("bad", [
    {"experiment": []},
    {"experiment": [{"env": "atari"}]},
    {"experiment": [{"mappers": ["octomap"]}]},
    {"experiment": [{"levels": [3]}]},
    {"experiment": [{"gammas": [1.5]}]},
    {"experiment": [{"lr": [3e-4]}]},
    {"experiment": [{"eval": {"layouts": 2, "starts": 2}}]},
    {"experiment": [{"seeds": [1000], "eval": {"seed": 1000}}]},
    {"experiment": [{"n_envs": 4, "eval": {"seed": 2}}]},
    {"experiment": [{"name": "a"}, {"name": "a"}]},
    {"experiment": [{"env": "mars", "tracks": ["austria"]}]},
    {"experiment": [{"seeds": [0, 0]}]},
])
def test_invalid_protocols_are_rejected_before_anything_runs(bad) -> None:
    with pytest.raises(spikemap.InvalidParameterError):
        parse_protocol(bad)


@pytest.mark.parametrize("table, message", [
    ({"steps": 1000.5}, "steps must be an integer, got 1000.5"),
    ({"steps": True}, "steps must be an integer, got True"),
    ({"steps": "100k"}, "steps must be an integer"),
    ({"steps": [1000]}, "steps must be an integer"),
    ({"levels": [[1]]}, "levels must be an integer"),
    ({"seeds": [0.5]}, "seeds must be an integer"),
    ({"gammas": [[0.99]]}, "gammas must be a finite number"),
    ({"lrs": [float("nan")]}, "lrs must be a finite number"),
    ({"mappers": [1]}, "mappers must be a string"),
    ({"name": 7}, "name must be a string"),
    ({"eval": {"layouts": float("inf")}}, "eval.layouts must be an integer"),
    ({"eval": {"seed": None}}, "eval.seed must be an integer"),
    ({"eval": {"random_baseline": "false"}}, "eval.random_baseline must be true or false"),
    ({"eval": {"render": 0}}, "eval.render must be true or false"),
])
def test_protocol_values_of_the_wrong_type_are_refused_not_coerced(table, message) -> None:
    # Coerced, 1000.5 steps would train 1000 and "false" would be true.
    with pytest.raises(spikemap.InvalidParameterError, match=re.escape(message)):
        parse_protocol({"experiment": [table]})


@pytest.mark.parametrize("name", [".partial", ".checkpoints", ".", "..", ".lock", ".hidden",
                                  "sweep.json", "a/b", "", "x" * 256])
def test_experiment_names_that_are_not_a_sweep_s_own_folder_are_refused(name) -> None:
    # `.partial` and `.checkpoints` are the store's (a run there is deleted
    # or hidden from the report), `..` writes outside the sweep folder.
    with pytest.raises(spikemap.InvalidParameterError, match="must be a folder name"):
        parse_protocol(tiny(name="p") | {"experiment": [{**tiny()["experiment"][0], "name": name}]})


def test_a_long_experiment_name_is_stored_like_any_other(tmp_path) -> None:
    # The run folder is at most NAME_MAX bytes; the staging folder must not
    # add to it.
    p = parse_protocol({"experiment": [{**tiny()["experiment"][0], "name": "x" * 250}]})
    store = RunStore(tmp_path)
    store.save(p.runs()[0].path, {"result.json": b"{}"})
    assert store.state(p.runs()[0].path) == "finished"


@pytest.mark.parametrize("ev, message", [
    ({"seed": -1}, "eval.seed must be >= 0, got -1"),
    ({"seed": 2**32}, "eval.seed must be <= 4294967295"),
    ({"layouts": 10**12}, "eval.layouts must be >= 1 and <= 1000000"),
])
def test_evaluation_seeds_and_sizes_are_checked_when_the_protocol_is_read(ev, message) -> None:
    with pytest.raises(spikemap.InvalidParameterError, match=re.escape(message)):
        parse_protocol(tiny(**ev))


@pytest.mark.parametrize("entry", [1, "mars", [{"env": "mars"}]])
def test_an_experiment_entry_that_is_not_a_table_is_refused(entry) -> None:
    with pytest.raises(spikemap.InvalidParameterError, match="must be a table"):
        parse_protocol({"experiment": [entry]})


def test_a_protocol_whose_runs_share_a_folder_makes_no_sweep_folder(tmp_path) -> None:
    path = write_protocol(tmp_path / "p.toml", tiny(seeds=(0, 0)))
    out = tmp_path / "sweep"
    r = subprocess.run([sys.executable, "-m", "spikemap", "sweep", str(path), "--out", str(out),
                        "--jobs", "1", "--no-progress"], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "share folders" in r.stderr, r.stderr
    assert not out.exists()


# -- the sweep folder ----------------------------------------------------------------


def test_store_writes_run_folders_whole_and_locks(tmp_path) -> None:
    store = RunStore(tmp_path)
    store.lock()
    with pytest.raises(SweepLockedError):
        RunStore(tmp_path).lock()
    store.save("e/a", {"error.json": b'{"error": "x"}'})
    assert store.state("e/a") == "failed"
    store.save("e/a", {"result.json": b"{}", "sub/f.txt": b"1"})
    assert store.state("e/a") == "finished" and not (tmp_path / "e/a/error.json").exists()
    assert (tmp_path / "e/a/sub/f.txt").read_text() == "1"
    with pytest.raises(ValueError):
        store.save("e/b", {"../escape": b""})
    store.unlock()
    RunStore(tmp_path).lock()  # free again


# -- statistics ---------------------------------------------------------------------------


def test_statistics_detect_a_difference_and_not_a_non_difference() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(150, 10, 9), rng.normal(100, 10, 9)
    r = compare(a, b)
    assert r["p_value"] < 0.01
    assert r["rel_ci_low"] < r["relative_difference"] < r["rel_ci_high"]
    assert r["rel_ci_low"] > 0.2 and r["rel_ci_high"] < 0.9  # true value 0.5
    same = compare(rng.normal(100, 10, 9), rng.normal(100, 10, 9))
    assert same["p_value"] > 0.05 and same["rel_ci_low"] < 0 < same["rel_ci_high"]
    # Too few runs: no interval, no test, but the means are there.
    one = compare([1.0], [2.0, 3.0])
    assert one["mean_a"] == 1.0 and np.isnan(one["p_value"])
    m, lo, hi = mean_ci([2.0])
    assert m == 2.0 and np.isnan(lo)


def test_paired_statistics_see_a_shift_that_the_spread_between_runs_hides() -> None:
    # Nine policies of very different skill, each measured two ways that
    # differ by about 5 %.
    rng = np.random.default_rng(1)
    b = rng.uniform(50, 300, 9)
    a = 1.05 * b + rng.normal(0, 1, 9)
    independent, paired = compare(a, b), compare(a, b, paired=True)
    assert independent["p_value"] > 0.5 and paired["p_value"] < 0.01
    assert 0 < paired["rel_ci_low"] < 0.05 < paired["rel_ci_high"] < 0.1
    # A pair with a missing value drops out as a pair.
    gap = compare(np.append(a, np.nan), np.append(b, 7.0), paired=True)
    assert gap["n_a"] == gap["n_b"] == 9 and gap["p_value"] == paired["p_value"]
    with pytest.raises(ValueError, match="differ in length"):
        compare([1.0, 2.0], [1.0], paired=True)


# -- sweeps ---------------------------------------------------------------------------------


def test_finished_runs_are_the_run_folders_not_the_stores_staging(tmp_path) -> None:
    # A run being stored waits in .partial/ until it is renamed into place
    # (and a kill leaves it there): `spikemap report` counted it as a second
    # run, or failed when the rename came between its listing and its read.
    for folder in ("mars/run-a", ".partial/mars__run-b-1234abcd", ".checkpoints/mars/run-c"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "result.json").write_text("{}")
    assert finished_runs(tmp_path) == [tmp_path / "mars" / "run-a"]
    assert RunStore(tmp_path).finished() == [tmp_path / "mars" / "run-a"]


def finished_attempts(out: Path) -> dict:
    return {str(p.relative_to(out)): json.loads((p / "result.json").read_text())["attempt"]
            for p in finished_runs(out)}


def descendants(pid: int) -> list[int]:
    """Live descendants of ``pid`` (from /proc)."""
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parents[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, frontier = [], [pid]
    while frontier:
        kids = [p for p, pp in parents.items() if pp in frontier]
        out += kids
        frontier = kids
    return out


def alive(pids: list[int]) -> bool:
    """Whether any of ``pids`` still runs (zombies count as ended)."""
    for p in pids:
        try:
            if (Path("/proc") / str(p) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                return True
        except OSError:
            pass
    return False


def ended(pids: list[int], timeout_s: float = 10.0) -> bool:
    """Waits up to ``timeout_s`` for every one of ``pids`` to end; whether
    they did."""
    deadline = time.monotonic() + timeout_s
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.02)
    return not alive(pids)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads processes from /proc")
def test_a_sweep_killed_half_way_resumes_without_losing_or_redoing_runs(tmp_path) -> None:
    proto = write_protocol(tmp_path / "p.toml", tiny(lrs=(3e-4, 1.98e-4, 9.9e-5)))
    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "spikemap", "sweep", str(proto), "--out",
                             str(out), "--jobs", "1", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not finished_attempts(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    helpers = descendants(proc.pid)  # the fork server and the running worker
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = finished_attempts(out)
    # They end with the sweep instead of computing on as orphans.
    assert helpers and ended(helpers)
    assert 1 <= len(before) < 3, "the sweep should be killed half-way"
    counts = sweep(load_protocol(proto), out, LocalExecutor(jobs=2), progress=False,
                   log=lambda _: None)
    assert counts["finished_before"] == len(before) and counts["ran"] == 3 - len(before)
    after = finished_attempts(out)
    assert len(after) == 3
    # Nothing finished was lost or redone: the same attempts are still there.
    assert {k: after[k] for k in before} == before
    assert not (out / ".partial").exists() or not any((out / ".partial").iterdir())
    # A third sweep has nothing left to do.
    again = sweep(load_protocol(proto), out, LocalExecutor(jobs=2), progress=False,
                  log=lambda _: None)
    assert again["ran"] == 0 and finished_attempts(out) == after


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads processes from /proc")
@pytest.mark.parametrize("group", [True, False], ids=["ctrl-c", "sigint-to-sweep"])
def test_ctrl_c_stops_a_sweep_s_queued_runs_and_keeps_the_finished(tmp_path, group) -> None:
    proto = write_protocol(tmp_path / "p.toml", tiny(lrs=(3e-4,), seeds=(0, 1, 2, 3, 4, 5)))
    out = tmp_path / "runs"
    # A session of its own: Ctrl-C signals the terminal's whole process group.
    # Output goes to a file: a pipe would be held open by the workers.
    err_file = tmp_path / "stderr"
    with open(err_file, "w") as err_out:
        proc = subprocess.Popen([sys.executable, "-m", "spikemap", "sweep", str(proto), "--out",
                                 str(out), "--jobs", "1", "--no-progress"],
                                stdout=subprocess.DEVNULL, stderr=err_out, start_new_session=True)
    deadline = time.monotonic() + 300
    while not finished_attempts(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    helpers = descendants(proc.pid)
    if group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    stopped = time.monotonic()
    try:
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert time.monotonic() - stopped < 20, "the queued runs should not run"
    err = err_file.read_text()
    assert proc.returncode == 130
    assert "Traceback" not in err and "interrupted" in err
    kept = finished_attempts(out)
    assert 1 <= len(kept) < 6
    # The running worker ended with the sweep; nothing is left computing.
    assert helpers and ended(helpers)
    # The next sweep keeps what finished and runs only the rest.
    states = [s for _, s in plan(load_protocol(proto), out)]
    assert states.count("finished") == len(kept) and "failed" not in states


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_does_not_stop_the_sweep(tmp_path) -> None:
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    (tracks / "broken.yaml").write_text("image: missing.png\nresolution: 0.05\n")
    data = tiny()
    data["experiment"].append({
        "name": "car", "env": "racecar", "tracks": ["broken"], "mappers": ["none"],
        "gammas": [0.99], "lrs": [3e-4], "steps": 64, "n_steps": 64, "n_epochs": 1,
        "eval": {"starts": 1, "random_baseline": False}})
    protocol = parse_protocol(data, tracks_dir=str(tracks))
    out = tmp_path / "runs"
    counts = sweep(protocol, out, LocalExecutor(jobs=2), progress=False, log=lambda _: None)
    assert counts["ran"] == 2 and counts["failed"] == 1
    states = dict((r.path, s) for r, s in plan(protocol, out))
    assert sorted(states.values()) == ["failed", "finished"]
    failed = next(p for p, s in states.items() if s == "failed")
    error = json.loads((out / failed / "error.json").read_text())
    assert "broken" in error["error"] or "missing" in error["error"]
    assert "Traceback" in error["traceback"]
    # Kept and skipped by default; rerun with retry_failed (and fails again).
    counts = sweep(protocol, out, LocalExecutor(jobs=2), progress=False, log=lambda _: None)
    assert counts["ran"] == 0 and counts["skipped_failed"] == 1
    counts = sweep(protocol, out, LocalExecutor(jobs=2), retry_failed=True, progress=False,
                   log=lambda _: None)
    assert counts["ran"] == 1 and counts["failed"] == 1
    assert json.loads((out / failed / "error.json").read_text())["attempt"] != error["attempt"]


def test_a_changed_protocol_is_refused_on_an_existing_sweep(tmp_path) -> None:
    p1 = parse_protocol(tiny())
    store = RunStore(tmp_path)
    run = p1.runs()[0]
    store.save(run.path, {"result.json": json.dumps({"spec": run.to_dict()}).encode()})
    assert plan(p1, tmp_path)[0][1] == "finished"
    changed = tiny()
    changed["experiment"][0]["n_epochs"] = 3
    with pytest.raises(spikemap.InvalidParameterError, match="other settings"):
        plan(parse_protocol(changed), tmp_path)


def test_a_running_run_reports_each_new_checkpoint_s_progress(tmp_path, monkeypatch) -> None:
    import spikemap.experiments.sweep as sweep_module

    monkeypatch.setattr(sweep_module, "PROGRESS_POLL_S", 0.02)
    data = tiny()
    data["experiment"][0]["steps"] = 384
    protocol = parse_protocol(data)
    run = protocol.runs()[0].path
    log: list[str] = []
    counts = sweep(protocol, tmp_path / "runs", LocalExecutor(jobs=1), progress=False,
                   log=log.append, checkpoint_every_s=0.0)
    assert counts["ran"] == 1
    # Checkpoints at every rollout after the first (64 steps each): each
    # one seen is reported once, in order, before the run's "done" line.
    reported = [int(line.split(": ")[1].split(" of ")[0].replace(",", "")) for line in log
                if line.startswith(f"{run}: ") and line.endswith(" h trained")]
    assert reported and reported == sorted(set(reported))
    assert set(reported) <= {64, 128, 192, 256, 320}
    assert all(f" of 384 steps, " in line for line in log
               if line.startswith(f"{run}: ") and line.endswith(" h trained"))
    # Once trained, its evaluation's progress (the one layout) may be seen.
    assert all(line.endswith(" of 1 evaluations done") for line in log
               if line.startswith(f"{run}: trained (384 steps, "))
    done = next(i for i, line in enumerate(log) if line.startswith("[1/1] done"))
    assert all(log.index(line) < done for line in log if line.startswith(f"{run}: "))
    # Without checkpoints there is nothing to report.
    log.clear()
    sweep(parse_protocol(tiny()), tmp_path / "plain", LocalExecutor(jobs=1), progress=False,
          log=log.append, checkpoint_every_s=None)
    assert not [line for line in log if line.startswith(f"{run}: ")]


def test_a_damaged_result_file_is_named_and_nothing_is_rewritten(tmp_path) -> None:
    from spikemap.experiments.report import report

    protocol = parse_protocol(tiny())
    out = tmp_path / "runs"
    sweep(protocol, out, LocalExecutor(jobs=1), progress=False, log=lambda _: None,
          checkpoint_every_s=None)
    (result,) = out.glob("*/*/result.json")
    result.write_text("{ not json")
    before = {p: p.read_bytes() for p in result.parent.rglob("*") if p.is_file()}
    # A traceback from the JSON parser before; now the file and the way out.
    for call in (lambda: sweep(protocol, out, LocalExecutor(jobs=1), progress=False,
                               log=lambda _: None, checkpoint_every_s=None),
                 lambda: report(out, tmp_path / "report")):
        with pytest.raises(RunFileError, match=f"{result} is not valid JSON.*remove its run folder"):
            call()
    assert isinstance(RunFileError("x"), ValueError)
    assert {p: p.read_bytes() for p in result.parent.rglob("*") if p.is_file()} == before
    # JSON that parses but is not a finished run's (edited, another version).
    for text, missing in [("{}", "KeyError: 'spec'"), ("[1, 2]", "TypeError"),
                          ('{"spec": {"experiment": "x"}}', "KeyError: 'path'")]:
        result.write_text(text)
        with pytest.raises(RunFileError, match=f"{re.escape(str(result))} .*lacks what a finished run holds "
                                               f"\\({missing}"):
            report(out, tmp_path / "report")
        with pytest.raises(RunFileError, match=f"{re.escape(str(result))}.* removing its run folder"):
            sweep(protocol, out, LocalExecutor(jobs=1), progress=False, log=lambda _: None,
                  checkpoint_every_s=None)


@pytest.mark.slow
def test_a_two_run_sweep_on_local_ray(tmp_path, monkeypatch) -> None:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'spikemap[distributed]')")
    import spikemap.experiments.sweep as sweep_module
    from spikemap.experiments.executors import RayExecutor
    from spikemap.rl import train

    monkeypatch.setattr(sweep_module, "PROGRESS_POLL_S", 0.02)

    protocol = parse_protocol(tiny(lrs=(3e-4, 9.9e-5)))
    # A checkpoint left by an interrupted run of the first spec (on this
    # machine, which shares its file system with the local Ray workers).
    first = protocol.runs()[0]
    out = tmp_path / "runs"
    train(first.train_config(tmp_path / "elsewhere", first.ogm_shape()),
          checkpoint_dir=out / ".checkpoints" / first.path, checkpoint_every_s=0.0)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        log: list[str] = []
        counts = sweep(protocol, out, RayExecutor(checkpoints=True), progress=False,
                       log=log.append, checkpoint_every_s=0.0)
    finally:
        ray.shutdown()
    assert counts["ran"] == 2 and counts["failed"] == 0
    # The tasks' checkpoints (in the shared folder) were reported as they came.
    assert any(line.endswith(" h trained") and " of 128 steps, " in line for line in log), log
    assert len(finished_attempts(out)) == 2
    results = {r.path: json.loads((out / r.path / "result.json").read_text()) for r in protocol.runs()}
    assert results[first.path]["train"]["resumed_at_timesteps"] == [64]
    assert [r["train"]["resumed_at_timesteps"] for p, r in results.items() if p != first.path] == [[]]
    assert not (out / ".checkpoints" / first.path).exists()


# -- sweep -> report --------------------------------------------------------------------------


@pytest.mark.slow
def test_quick_protocol_sweep_then_report(tmp_path) -> None:
    from spikemap import cli

    runs, rep = tmp_path / "runs", tmp_path / "report"
    assert cli.main(["sweep", str(PROTOCOLS / "quick.toml"), "--out", str(runs),
                     "--no-progress"]) == 0
    assert len(finished_attempts(runs)) == 5
    assert cli.main(["report", str(runs), "--out", str(rep)]) == 0
    md = (rep / "report.md").read_text()
    assert "### Training (the paper's Table II)" in md and "vsa vs none" in md
    assert "unseen layouts" in md and "random policy" in md
    for png in ("mars-curves-l1.png", "mars-generalisation.png", "mars-trajectory-vsa.png"):
        assert (rep / png).stat().st_size > 5000, png
        assert png in md
    import pandas as pd

    table = pd.read_csv(rep / "evaluations.csv")
    assert len(table) == 5 and set(table["mapper"]) == {"none", "vsa", "random"}
    assert (table["episodes"] == 3).all()
    # The report is a function of the run folders: regenerating gives the same text.
    assert cli.main(["report", str(runs), "--out", str(tmp_path / "again")]) == 0
    again = (tmp_path / "again" / "report.md").read_text()
    assert again.replace(str(tmp_path / "again"), str(rep)) == md


def fake_finished_run(root: Path, spec, det: list, stoch: Optional[list] = None,
                      seed: int = 1000) -> Path:
    """A run folder as the sweep leaves it (result.json naming its
    deterministic evaluation, or the random policy's for a random-baseline
    spec), plus a stochastic evaluation written later the way ``spikemap
    evaluate --run`` writes it; the evaluation's layout seeds start at
    ``seed``."""
    folder = root / spec.path
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"timesteps": spec.steps}))

    def evaluation(rewards, deterministic, file):
        return {"target": spec.target, "unit": "layouts",
                "policy": "random" if spec.kind == "random" else "trained", "rewards": rewards,
                "seeds": [seed + i for i in range(len(rewards))],
                "mean_reward": float(np.mean(rewards)), "std_reward": float(np.std(rewards)),
                "deterministic": deterministic, "file": file}

    recorded = evaluation(det, True, f"eval-{spec.target}-det-s1000x3.json")
    (folder / recorded["file"]).write_text(json.dumps(recorded))
    if stoch is not None:
        later = evaluation(stoch, False, f"eval-{spec.target}-stoch-s1000x3.json")
        (folder / later["file"]).write_text(json.dumps(later))
    train = (None if spec.kind == "random"
             else {"mean_episode_reward": 1.0, "episodes": 3, "steps_per_second": 1.0})
    result = {"path": spec.path, "spec": spec.to_dict(), "status": "finished", "train": train,
              "evaluations": [recorded], "wall_seconds": 1.0}
    (folder / "result.json").write_text(json.dumps(result))
    return folder


def test_report_puts_later_stochastic_evaluations_beside_the_sweeps(tmp_path) -> None:
    import pandas as pd

    from spikemap.experiments.report import report

    data = tiny(lrs=(3e-4, 1e-4))
    data["experiment"][0]["mappers"] = ["none", "vsa"]
    specs = [s for s in parse_protocol(data).runs() if s.kind == "train"]
    assert len(specs) == 4
    for s in specs:
        # vsa collapses under its most likely action and not when sampling.
        det = [-10.0, -12.0, -11.0] if s.mapper == "vsa" else [100.0, 110.0, 90.0]
        stoch = [300.0, 310.0, 290.0] if s.mapper == "vsa" else [120.0, 100.0, 110.0]
        fake_finished_run(tmp_path / "runs", s, det, stoch if s.lr == 3e-4 else None)
    md = report(tmp_path / "runs", tmp_path / "report").read_text()
    table = pd.read_csv(tmp_path / "report" / "evaluations.csv")
    assert sorted(table["policy"].value_counts().items()) == [("det", 4), ("stoch", 2)]
    assert "| l1 | vsa | det | 2 | -11.0" in md
    assert "| l1 | vsa | stoch | 1 | 300.0 |" in md and "| l1 | none | stoch | 1 | 110.0 |" in md
    claims = [line for line in md.splitlines() if line.startswith("| vsa vs none |")]
    assert [c.split(" | ")[2] for c in claims] == ["det", "stoch"]
    assert "+173%" in claims[1] and "-111%" in claims[0]
    assert (tmp_path / "report" / "mars-generalisation-stoch.png").stat().st_size > 5000
    # The sweep's own evaluation is read once, not again from its file.
    assert len(table[(table["policy"] == "det") & (table["mapper"] == "vsa")]) == 2


@pytest.mark.slow
def test_a_protocol_can_also_evaluate_the_sampled_policy(tmp_path) -> None:
    from spikemap.experiments.report import load_runs

    protocol = parse_protocol(tiny(stochastic=True))
    (spec,) = protocol.runs()
    assert spec.eval_stochastic
    # A spec recorded before the option existed reads as without it.
    legacy = {k: v for k, v in spec.to_dict().items() if k != "eval_stochastic"}
    assert type(spec).from_dict(legacy) == parse_protocol(tiny()).runs()[0]
    out = tmp_path / "runs"
    counts = sweep(protocol, out, LocalExecutor(jobs=1), progress=False, log=lambda _: None)
    assert counts["ran"] == 1
    result = json.loads(next(out.glob("*/*/result.json")).read_text())
    assert [e["deterministic"] for e in result["evaluations"]] == [True, False]
    assert sorted(p.name for p in next(out.glob("*/*/")).glob("eval-*.json")) == [
        "eval-l1-det-s1000x1.json", "eval-l1-stoch-s1000x1.json"]
    _, evals = load_runs(out)
    assert sorted(evals["policy"]) == ["det", "stoch"]


def test_pooled_claims_compare_only_the_levels_both_mappers_have(tmp_path) -> None:
    from spikemap.experiments.report import report

    data = tiny()
    data["experiment"][0].update(mappers=["none", "vsa"], levels=[1, 5, 10])
    # A sweep in progress: vsa has not reached level 10 yet.
    specs = [s for s in parse_protocol(data).runs() if s.kind == "train"
             and not (s.mapper == "vsa" and s.level == 10)]
    for s in specs:
        reward = {1: 100.0, 5: 50.0, 10: 400.0}[s.level] + (10.0 if s.mapper == "vsa" else 0.0)
        fake_finished_run(tmp_path / "runs", s, [reward] * 3)
    md = report(tmp_path / "runs", tmp_path / "report").read_text()
    (pooled,) = [line for line in md.splitlines() if line.startswith("| vsa vs none | all |")]
    cells = [c.strip() for c in pooled.strip("|").split("|")]
    # Levels 1 and 5 only: 85 against 75, not against the 183.3 of all three.
    assert cells[3:6] == ["2/2", "85.0", "75.0"], cells


def test_report_compares_mappers_trained_in_different_experiments(tmp_path) -> None:
    from spikemap.experiments.report import report

    base = tiny(lrs=(3e-4, 1e-4))["experiment"][0]
    exact = {**base, "mappers": ["none", "vsa"],
             "eval": {"layouts": 3, "random_baseline": True, "render": False}}
    spiking = {**base, "name": "mars-spiking", "mappers": ["spiking"]}
    reward = {"none": 100.0, "vsa": 110.0, "spiking": 130.0, "random": -50.0}
    for s in parse_protocol({"name": "x", "experiment": [exact, spiking]}).runs():
        extra = 2.0 if s.lr == 1e-4 else 0.0
        fake_finished_run(tmp_path / "runs", s, [reward[s.mapper if s.kind == "train"
                                                        else "random"] + extra] * 3)
    md = report(tmp_path / "runs", tmp_path / "report").read_text()
    across = md[md.index("## Claims across experiments (MarsExplorer)"):]
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")]
            for line in across.splitlines() if line.startswith("| ") and " vs " in line
            and not line.startswith("| A vs B")}
    assert set(rows) == {"spiking vs vsa", "spiking vs none"}
    assert rows["spiking vs vsa"][1:7] == ["l1", "det", "2/2", "131.0", "111.0", "+18%"]
    # The spiking experiment has no random runs: the exact one's, evaluated
    # on the same layouts, stand in.
    assert "| l1 | spiking | det | 2 | 131.0 [118.3, 143.7] | -50.0 |" in md
    # Evaluated on other layouts, the spiking runs are compared with nothing.
    other = tmp_path / "other"
    for s in parse_protocol({"name": "x", "experiment": [exact, spiking]}).runs():
        fake_finished_run(other, s, [reward[s.mapper if s.kind == "train" else "random"]] * 3,
                          seed=2000 if s.mapper == "spiking" else 1000)
    md = report(other, tmp_path / "report2").read_text()
    assert "Claims across experiments" not in md
    assert "| l1 | spiking | det | 2 | 130.0 [130.0, 130.0] | n/a |" in md


def test_the_tracks_folder_comes_from_the_argument_the_environment_or_nowhere(tmp_path, monkeypatch) -> None:
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    path = PROTOCOLS / "racecar_reduced.toml"
    monkeypatch.delenv("SPIKEMAP_TRACKS_DIR", raising=False)
    # The shipped protocols point nowhere: a fresh clone has no tracks.
    assert load_protocol(path).tracks_dir is None
    monkeypatch.setenv("SPIKEMAP_TRACKS_DIR", f"{tracks}{os.pathsep}{tmp_path / 'other'}")
    assert load_protocol(path).tracks_dir == str(tracks.resolve())
    # An explicit folder wins, recorded absolute (a relative one resolves
    # against the working directory, so a resumed sweep matches its runs).
    monkeypatch.chdir(tmp_path)
    assert load_protocol(path, tracks_dir="other").tracks_dir == str((tmp_path / "other").resolve())


def test_report_keeps_evaluations_through_another_mapper_apart(tmp_path) -> None:
    import pandas as pd

    from spikemap.experiments.report import report

    data = tiny(lrs=(3e-4, 1e-4))
    data["experiment"][0].update(mappers=["vsa"], levels=[1, 5])
    specs = [s for s in parse_protocol(data).runs() if s.kind == "train"]
    for s in specs:
        folder = fake_finished_run(tmp_path / "runs", s, [100.0, 110.0, 90.0])
        if s.target != "l1":
            continue  # level 5: no evaluation through spiking (yet)
        # `spikemap evaluate --mapper spiking` on the same policy, later.
        via = {"target": s.target, "unit": "layouts", "policy": "trained",
               "rewards": [50.0, 60.0, 40.0], "mean_reward": 50.0, "std_reward": 8.2,
               "deterministic": True, "mapper": "spiking", "trained_mapper": "vsa",
               "file": f"eval-{s.target}-det-via-spiking-s1000x3.json"}
        (folder / via["file"]).write_text(json.dumps(via))
    md = report(tmp_path / "runs", tmp_path / "report").read_text()
    table = pd.read_csv(tmp_path / "report" / "evaluations.csv")
    assert sorted(table["mapper"].value_counts().items()) == [("vsa", 4), ("vsa→spiking", 2)]
    assert "| l1 | vsa | det | 2 | 100.0" in md and "| l1 | vsa→spiking | det | 2 | 50.0" in md
    claim = [line for line in md.splitlines() if line.startswith("| vsa→spiking vs vsa |")]
    assert len(claim) == 1 and "-50%" in claim[0]


@pytest.mark.slow
def test_transfer_retrains_a_run_that_reproduces_and_evaluates_it_through_spiking(
        tmp_path, capsys) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benches"))
    import transfer

    data = tiny()
    data["experiment"][0]["mappers"] = ["vsa"]
    out = tmp_path / "runs"
    sweep(load_protocol(write_protocol(tmp_path / "p.toml", data)), out, LocalExecutor(1),
          progress=False)
    (run,) = finished_attempts(out)
    folder = out / run
    (folder / "model.zip").unlink(missing_ok=True)  # a committed sweep folder has none
    assert transfer.main([str(folder), "--mapper", "spiking"]) == 0
    log = capsys.readouterr().out
    assert "reproduces the committed monitor.csv" in log
    (via,) = folder.glob("eval-l1-det-via-spiking-*.json")
    assert json.loads(via.read_text())["trained_mapper"] == "vsa"
    # Resumable: a second call finds the evaluation and does nothing.
    assert transfer.main([str(folder), "--mapper", "spiking"]) == 0
    assert "already evaluated through spiking" in capsys.readouterr().out


def test_report_names_a_damaged_run_file_and_claims_nothing(tmp_path) -> None:
    from spikemap.experiments.report import report

    specs = [s for s in parse_protocol(tiny(lrs=(3e-4, 1e-4))).runs() if s.kind == "train"]
    runs, out = tmp_path / "runs", tmp_path / "report"
    folders = [fake_finished_run(runs, s, [1.0, 2.0, 3.0]) for s in specs]
    monitor = folders[0] / "monitor.csv"
    config = folders[0] / "config.json"
    for damage, named in [
        (lambda: monitor.write_text('#{"t_start": 0}\nr,l,t\n1.0,5,0.1\nno comma here\n'), monitor),
        (lambda: monitor.write_text('#{"t_start": 0}\nr,l,t\nabc,5,0.1\n'), monitor),
        (lambda: (monitor.write_text('#{"t_start": 0}\nr,l,t\n1.0,5,0.1\n'),
                  config.write_text('{"config": {}}')), config),
        (lambda: (runs / "sweep.json").write_text('{"runs": 5}'), runs / "sweep.json"),
    ]:
        damage()
        with pytest.raises(RunFileError, match=re.escape(str(named))):
            report(runs, out)
        assert not (out / "report.md").exists() and not (out / "runs.csv").exists()
        monitor.unlink(missing_ok=True)
        config.write_text(json.dumps({"timesteps": 128}))
        (runs / "sweep.json").unlink(missing_ok=True)
    # An evaluation whose rewards are all NaN has no best trajectory to show.
    result = json.loads((folders[1] / "result.json").read_text())
    result["evaluations"][0].update(mean_reward=float("nan"), rewards=[float("nan")] * 3,
                                    trajectory="traj-missing.npz")
    (folders[1] / "result.json").write_text(json.dumps(result))
    assert report(runs, out).exists()
