"""Bad command lines are one line naming the option and what was expected, exit 2, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.entry import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MAP = ROOT / "maps" / "sample" / "map.yaml"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--seed", "-1"], "prism-loc: error: argument --seed: expected an integer 0 .. 4294967295, got -1"),
        (["--port", "70000"], "prism-loc: error: argument --port: expected a port number 0 .. 65535, got 70000"),
        (["evaluate", "--log", "x", "--out", "o", "--seed", "x1"], "argument --seed: expected an integer 0 .."),
        (["simulate2d", "--out", "o", "--duration", "nan"], "argument --duration: expected a finite number of"),
        (["simulate2d", "--out", "o", "--stand-still", "-2"], "argument --stand-still: expected a finite number"),
        (["info", "x", "--max-map-cells", "0"], "argument --max-map-cells: expected a whole number >= 1, got 0"),
        (["bogus"], "prism-loc: error: argument COMMAND: invalid choice: 'bogus'"),
    ],
)
def test_a_bad_option_is_one_line_naming_it(argv, expected, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert expected in err and err.count("\n") == 1 and "Traceback" not in err and "usage:" not in err


def test_a_map_over_the_cell_limit_is_refused_from_its_header(capsys):
    assert main(["info", str(SAMPLE_MAP), "--max-map-cells", "1e5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"prism-loc: error: {SAMPLE_MAP.with_suffix('.pgm')}: image: 526 x 362 pixels = 190412 cells, more than the "
        "map limit of 100000 cells (raise it with max_cells / --max-map-cells; reading takes about 2 bytes a cell)"
    )
    assert main(["info", str(SAMPLE_MAP), "--max-map-cells", "190412"]) == 0


def test_a_reader_that_stops_early_is_not_an_error():
    code = "from app.entry import main; raise SystemExit(main(['info', 'maps/sample/drive.mcap']))"
    with subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        p.stdout.readline()
        p.stdout.close()  # as `| head -1` does
        err = p.stderr.read().decode()
        assert p.wait(timeout=60) == 0 and "Traceback" not in err, err


# --- the studio fails fast: the command line's own mistakes end it before any server starts -------------------------

MAP_3D = ROOT / "maps" / "sample3d" / "map.pcd"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--map", "maps/sample/nope.yaml"], "maps/sample/nope.yaml: map YAML file not found"),
        (["--log", "nope.mcap"], "nope.mcap: no such log file or folder"),
        (
            ["--backend", "ndt3d", "--map", "maps/sample/map.yaml"],
            "maps/sample/map.yaml: backend ndt3d needs a 3D point-cloud map (a .pcd), got .yaml",
        ),
        (["--params", "typo.yaml"], "typo.yaml: parameter file not found"),
        (["--backend", "ndt3d2"], "backend 'ndt3d2' is unknown; known backends: "),
    ],
)
def test_the_studio_refuses_a_bad_command_line_before_it_serves(argv, expected, monkeypatch, capsys):
    import app.studio.server as studio_server

    def no_server(*_args, **_kwargs):
        raise AssertionError("a server started for a command line that cannot open")

    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(studio_server, "start_studio", no_server)
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"prism-loc: error: {expected}") and captured.err.count("\n") == 1
    assert captured.out == ""  # no link printed: there is no page to open


def test_launch_py_with_a_missing_log_prints_no_link_and_exits_2():
    run = subprocess.run(
        [sys.executable, "launch.py", "--log", "nope.mcap", "--port", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (run.returncode, run.stdout, run.stderr) == (
        2,
        "",
        "prism-loc: error: nope.mcap: no such log file or folder\n",
    )


def test_the_studio_prints_its_own_link_only_and_replays_the_session_it_checked(monkeypatch, capsys):
    from polling import wait_until

    import app.studio.server as studio_server

    opened, started = [], []
    check, start = studio_server.open_source, studio_server.start_studio
    monkeypatch.setattr(studio_server, "open_source", lambda source: opened.append(check(source)) or opened[-1])
    monkeypatch.setattr(studio_server, "start_studio", lambda *a, **k: started.append(start(*a, **k)) or started[-1])

    def while_serving():  # the log was opened once, before the server started, and that session is the one replayed
        studio = started[0][1]
        wait_until(lambda: studio.controller.session is not None, what="the studio's session")
        assert studio.controller.session is opened[0] and len(opened) == 1

    monkeypatch.setattr(studio_server, "wait_until_interrupted", while_serving)
    assert main(["--port", "0"]) == 0  # the bundled 2D sample
    out = capsys.readouterr().out
    links = [line for line in out.splitlines() if "http://" in line or "ws://" in line]
    # viser's banner (its link without the token, which the guard refuses) is not shown above ours
    assert len(links) == 1 and "/?token=" in links[0] and "╭" not in out, out
    assert "backend laser2d" in out


# --- a missing optional extra is one line naming the extra, exit 2 ---------------------------------------------------


def test_simulate3d_without_open3d_names_the_extra(tmp_path):
    out = tmp_path / "world"
    code = (
        "import sys; sys.modules['open3d'] = None\n"  # as if open3d were not installed
        f"from app.entry import main; raise SystemExit(main(['simulate3d', '--out', {str(out)!r}]))"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert (run.returncode, run.stderr) == (
        2,
        "prism-loc: error: simulate3d needs open3d, which is not installed; "
        "the sim3d extra installs it: pip install -e '.[sim3d]'\n",
    )
    assert not out.exists()  # refused before the world was started


def test_tune_without_optuna_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)
    log = str(ROOT / "maps/sample/drive.mcap")
    argv = ["tune", "--log", log, "--reference", "/ground_truth", "--space", "sigma_hit", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        "prism-loc: error: tune needs optuna, which is not installed; the tune extra installs it: pip install -e '.[tune]'\n"
    )


def test_any_command_reaching_a_missing_extra_is_one_line_and_other_import_errors_stay_bugs(monkeypatch, capsys):
    import importlib

    import app.commands.info as info

    monkeypatch.setitem(sys.modules, "trimesh", None)
    monkeypatch.setattr(info, "run", lambda _args: importlib.import_module("trimesh"))
    assert main(["info", "x.mcap"]) == 2
    assert capsys.readouterr().err == (
        "prism-loc: error: info needs trimesh, which is not installed; "
        "the sim3d extra installs it: pip install -e '.[sim3d]'\n"
    )
    monkeypatch.setattr(info, "run", lambda _args: importlib.import_module("prism_loc_no_such_module"))
    with pytest.raises(ModuleNotFoundError):  # not an extra: a bug, with its traceback
        main(["info", "x.mcap"])
