"""Command-line conventions: defaults in --help, --version, errors that
name flags, no run folder for invalid arguments, and optional extras that
fail at once with the install hint."""

import subprocess
import sys

import pytest

import spikemap
from spikemap import _extras
from spikemap.cli import COMMANDS, build_parser, main


def _help(capsys, *argv):
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("name", [c for c in COMMANDS if c != "fidelity"])
def test_help_of_every_command_shows_the_defaults_of_its_options(capsys, name):
    out = " ".join(_help(capsys, name).split())
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices[name]
    for action in sub._actions:
        if action.option_strings and action.dest != "help" and action.default is not None \
                and action.help is not None and not isinstance(action.default, bool):
            assert f"(default: {action.default})" in out, (name, action.dest)
    # No empty default, and no option that states its default twice.
    assert "(default: None)" not in out, name
    for action in sub._actions:
        text = sub.formatter_class(name)._get_help_string(action)
        assert text.count("(default:") <= 1, (name, action.dest, text)


def test_fidelity_help_shows_its_defaults(capsys):
    out = " ".join(_help(capsys, "fidelity").split())
    assert "(default: out/fidelity)" in out and "(default: 90)" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"spikemap {spikemap.__version__}"


def test_errors_name_the_flags_and_no_run_folder_is_made(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--n-envs", "0", "--out", str(run)]) == 2
    assert "--n-envs must be >= 1" in capsys.readouterr().err
    assert main(["train", "--env", "racecar", "--track", "no_such_track", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "--tracks-dir" in err and "tracks_dir" not in err
    assert main(["train", "--track", "x", "--out", str(run)]) == 2
    assert "--track applies to --env 'racecar'" in capsys.readouterr().err
    assert not run.exists()


def test_train_without_torch_fails_at_once_with_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch raises ImportError
    run = tmp_path / "run"
    assert main(["train", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "needs torch" in err and "spikemap[rl]" in err
    assert not run.exists()


def test_plots_without_matplotlib_name_the_plots_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(SystemExit) as exit_:
        main(["fidelity", "--out", str(tmp_path / "f"), "--quick"])
    assert exit_.value.code == 2
    assert "spikemap[plots]" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()


def test_every_extra_module_is_listed_under_its_extra_in_pyproject():
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")

    pyproject = tomllib.loads((Path(__file__).parents[2] / "python" / "pyproject.toml").read_text())
    extras = pyproject["project"]["optional-dependencies"]
    for extra, modules in _extras.EXTRA_MODULES.items():
        names = {r.split(";")[0].split(">")[0].split("=")[0].split("<")[0].strip().replace("-", "_")
                 for r in extras[extra]}
        for module in modules:
            assert module in names, (extra, module)


def test_python_dash_m_spikemap_version():
    out = subprocess.run([sys.executable, "-m", "spikemap", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == f"spikemap {spikemap.__version__}"


def test_evaluate_sweep_and_report_errors_name_the_flags_and_write_nothing(tmp_path, capsys):
    import dataclasses
    import json
    from pathlib import Path

    from spikemap.rl import TrainConfig

    run = tmp_path / "run"
    run.mkdir()
    config = TrainConfig(mapper="none", out=str(run))
    (run / "config.json").write_text(json.dumps({"config": dataclasses.asdict(config)}))
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    protocol = str(Path(__file__).parents[2] / "protocols" / "quick.toml")
    cases = [
        (["evaluate", "--run", str(tmp_path / "missing")], "is not a run folder"),
        (["evaluate", "--run", str(run), "--layouts", "0"], "--layouts/--starts must be >= 1"),
        (["evaluate", "--run", str(run), "--random-policy", "--starts", "-2"],
         "--layouts/--starts must be >= 1"),
        (["evaluate", "--run", str(run), "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["evaluate", "--run", str(run), "--seed", "0"], "--seed 0: evaluation seeds 0..24"),
        (["evaluate", "--run", str(run), "--stall-seconds", "10"],
         "--stall-seconds applies to race-car runs only"),
        (["evaluate", "--run", str(run), "--track", "austria"],
         "--track applies to race-car runs only"),
        (["sweep", protocol, "--out", str(a_file)], f"--out {a_file} exists and is not a folder"),
        (["sweep", protocol, "--out", str(tmp_path / "sweep"), "--jobs", "0"],
         "--jobs must be >= 1"),
        (["report", str(tmp_path / "missing"), "--out", str(tmp_path / "report")],
         "does not exist"),
        (["report", str(run), "--out", str(a_file)], f"--out {a_file} exists and is not a folder"),
        (["sweep", protocol, "--out", str(a_file / "sub")], f"{a_file} exists and is not a folder"),
        (["report", str(run), "--out", str(a_file / "sub")], f"{a_file} exists and is not a folder"),
        (["train", "--mapper", "none", "--out", str(a_file)],
         f"--out {a_file} exists and is not a folder"),
        (["train", "--mapper", "none", "--out", str(tmp_path / "new"), "--checkpoint-dir",
          str(a_file)], f"--checkpoint-dir {a_file} exists and is not a folder"),
        # A finished run is never trained over.
        (["train", "--mapper", "none", "--out", str(run)], f"--out {run} holds a finished run"),
    ]
    for argv, text in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert text in err, (argv, err)
        for keyword in ("episodes", "stall_timeout_s", "seed=", "out=", "jobs=", "checkpoint_dir"):
            assert keyword not in err, (argv, err)
    assert [p.name for p in run.iterdir()] == ["config.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "run"]
    assert a_file.read_text() == "x"


@pytest.mark.parametrize("module", ["spikemap.demo", "spikemap.examples"])
def test_an_out_path_that_is_a_file_is_an_argparse_error_before_any_work(module, tmp_path):
    import importlib

    afile = tmp_path / "afile"
    afile.write_text("x")
    for out in (afile, afile / "sub"):
        with pytest.raises(SystemExit) as exit_:
            importlib.import_module(module).main(["--out", str(out)])
        assert exit_.value.code == 2
    assert afile.read_text() == "x"
