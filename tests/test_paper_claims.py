"""benchmarks/paper_claims.py's quick run (the table's structure and its C8 loop check).

The quick run's Fig. 9 map is a window around a loop of the Fig. 9 map that an independent
implementation of the model (scipy, exact events) confirmed (issue 26: v = 1.1533,
|beta0| ~ 0.285, Omega0 = psi0 = 0): its loop columns must be found and kept at dt/2.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location(
        "paper_claims", ROOT / "benchmarks" / "paper_claims.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rows(text: str) -> dict[str, list[str]]:
    out = {}
    for line in text.splitlines():
        if line.startswith("| C"):
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            out.setdefault(cells[0], cells)
    return out


def test_quick_run_writes_every_claim_with_its_geometry_resolution_and_dt_check(tmp_path):
    pc = _module()
    out = tmp_path / "claims.md"
    assert pc.main(["--quick", "--zetas", "0.2", "--out", str(out)]) == 0
    text = out.read_text()
    rows = _rows(text)
    assert list(rows) == list(pc.CLAIMS)
    for claim, cells in rows.items():
        assert len(cells) == 7, (claim, cells)  # claim, where, geometry, resolution, dt
        assert cells[5] in ("pass", "**fail**")  # check, result, measured
        assert cells[2] and cells[3] and cells[4], (claim, cells)
    assert rows["C1"][5] == "pass"  # the Fig. 3 case ends stable (at dt/2 too)
    assert "dt/2: stable" in rows["C1"][4]
    # the loop of the Fig. 9 window is found and still there at dt/2
    assert rows["C8b"][5] == "pass", rows["C8b"]
    assert "keep a loop" in rows["C8b"][4] and "first repelled |beta0| 0.28" in rows["C8b"][6]
    assert "trajectories/s in this run" in text
    assert "## Robustness" not in text  # one zeta: no robustness table


@pytest.mark.parametrize("zetas", ["abc", "-1", ""])
def test_bad_zetas_are_refused_with_one_line(zetas, capsys):
    assert _module().main(["--zetas", zetas, "--out", "/nonexistent/x.md"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --zetas=")
