"""`suitcase-jax simulate`: summary, JSON, PNG, and one-line errors with exit status 2."""

import json

import pytest

from suitcase_jax.cli import main


def test_simulate_writes_json_and_plot(tmp_path, capsys):
    js, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = main(
        [
            "simulate",
            "--set",
            "beta0=-0.2",
            "--set",
            "psi0=0.1",
            "--set",
            "t_end=1.0",
            "--json",
            str(js),
            "--plot",
            str(png),
            "--events",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    data = json.loads(js.read_text())
    assert data["outcome"] in out and data["initial"]["beta0"] == -0.2
    assert data["params"]["t_end"] == 1.0 and data["params"]["c"] > 0  # resolved damping
    assert data["events"] and data["events"][0]["event"] == "touchdown"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--set", "h=0.7"], "h=0.7"),
        (["--set", "speed=2"], "'speed'"),
        (["--set", "v=fast"], "v='fast'"),
        (["--set", "beta0=0.3"], "beta0=0.3"),
        (["--set", "mode=Q"], "'Q'"),
        (["--set", "v"], "NAME=VALUE"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle, capsys, tmp_path):
    js = tmp_path / "never.json"
    rc = main(["simulate", *args, "--json", str(js)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("error:") and needle in err
    assert not js.exists()
