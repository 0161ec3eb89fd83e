"""The lunarmc CLI: subcommands, exit status 2 with one-line messages, propagate outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lunarmc.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = str(ROOT / "config" / "default.yaml")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "lunarmc", *args], capture_output=True, text=True, cwd=ROOT)


def test_bad_field_exits_2_with_one_line_naming_it():
    res = run_cli("config", "validate", "--config", DEFAULT, "--set", "forces.truth.sunn=true")
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "forces.truth.sunn" in lines[0]


def test_missing_config_file_exits_2_naming_it():
    res = run_cli("propagate", "--config", "config/does_not_exist.yaml", "--out", "/tmp/x")
    assert res.returncode == 2
    assert "does_not_exist.yaml" in res.stderr


def test_missing_gravity_file_with_error_policy_names_field(tmp_path, capsys):
    rc = main(["propagate", "--config", DEFAULT, "--set", "gravity.truth.file=/nonexistent/field.cof",
               "--set", "gravity.truth.missing_file=error", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "gravity.truth.file" in err and "/nonexistent/field.cof" in err


def test_propagate_writes_state_and_trajectory(tmp_path):
    from lunarmc.tables import read_table

    out = tmp_path / "p"
    rc = main(["propagate", "--config", DEFAULT, "--set", "propagate.duration_s=3600", "--set",
               "gravity.truth.degree=8", "--set", "propagate.n_out=61", "--out", str(out)])
    assert rc == 0
    state = json.loads((out / "final_state.json").read_text())
    assert set(["t_s", "r_mci_m", "v_mci_mps", "models"]) <= set(state)
    assert state["t_s"] == pytest.approx(3600.0)
    assert state["models"]["gravity"]["degree"] == 8
    df, meta = read_table(out / "trajectory.parquet")
    assert len(df) == 61
    # the last row of the trajectory is the final state
    np.testing.assert_allclose(df[["x_mci_m", "y_mci_m", "z_mci_m"]].to_numpy()[-1], state["r_mci_m"], rtol=0, atol=1e-6)
    assert meta["units"]["x_mci_m"] == "m"
    # a near-circular 200 km orbit stays near 200 km (within the field's ~few km signature)
    assert np.all(np.abs(df["height_m"] - 200e3) < 20e3)


def test_builtin_fallback_is_reported(tmp_path):
    out = tmp_path / "b"
    with pytest.warns(UserWarning, match="built-in"):
        rc = main(["propagate", "--config", DEFAULT, "--set", "gravity.truth.file=/nonexistent/field.cof",
                   "--set", "propagate.duration_s=600", "--out", str(out)])
    assert rc == 0
    models = json.loads((out / "final_state.json").read_text())["models"]
    assert "built-in" in models["gravity_note"]
    assert models["gravity"]["degree"] <= 8


def test_help_lists_subcommands():
    res = run_cli("--help")
    assert res.returncode == 0
    for name in ("propagate", "verify", "config"):
        assert name in res.stdout


def test_omission_bad_input_exits_2(tmp_path):
    """The force-model ranking: a bad setting and a missing omission table are one-line errors
    naming the field / the file (exit 2)."""
    res = run_cli("omission", "--config", DEFAULT, "--set", "omission.refinement=1", "--mission", "descent",
                  "--out", str(tmp_path))
    assert res.returncode == 2 and "omission.refinement" in res.stderr
    missing = tmp_path / "omission_descent.parquet"
    res = run_cli("rank", "--config", DEFAULT, "--set", "montecarlo.scenarios=[]", "--mc-dir", str(tmp_path),
                  "--omission", str(missing), "--out", str(tmp_path / "rank"))
    assert res.returncode == 2 and str(missing) in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1

