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
