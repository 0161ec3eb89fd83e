"""The per-run truth anomaly model (lunarmc.gravity.anomaly), the ``field`` error-source kind
and the config checks of the anomaly settings. (Its size along the nominal descent and the
phasing orbit against an independent estimate is in test_descent_montecarlo.py and
test_rendezvous_montecarlo.py.)"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from lunarmc.config import load_config, validate_config
from lunarmc.errors import ConfigError
from lunarmc.gravity.anomaly import truth_anomaly
from lunarmc.mc.dispersions import mission_error_sources, parse_error_source
from lunarmc.mc.samplers import inputs_by_source, one_at_a_time_cases, sample_inputs
from lunarmc.mc.seeding import seed_sequence_from_seed

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("LUNARMC_DATA_DIR", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="module")
def cfg():
    c = load_config(ROOT / "config" / "default.yaml")
    if not (DATA / "LP165P.cof").is_file():
        pytest.skip("LP165P.cof not available")
    c["paths"]["data_dir"] = str(DATA)
    return c


def test_field_kind_sources():
    s = parse_error_source({"name": "g", "kind": "field", "group": "gravity_model", "params": {"degree_max": 12}})
    assert s.kind == "field" and s.columns == [] and not s.is_sampled and s.params == {"degree_max": 12}
    assert s.to_dict()["params"] == {"degree_max": 12}
    with pytest.raises(ConfigError, match="distribution"):
        parse_error_source({"name": "g", "kind": "field", "distribution": "normal"})
    srcs = mission_error_sources({}, "descent")
    cases = one_at_a_time_cases(srcs)
    on = [c for c in cases if c.label == "gravity_coefficients:on"]
    assert len(on) == 1
    got = {x.name: x.enabled for x in on[0].sources}
    assert got["gravity_coefficients"] and not got["mascon_mass_scale"]
    nominal = next(c for c in cases if c.label == "nominal")
    assert not next(x for x in nominal.sources if x.name == "gravity_coefficients").enabled
    # no input column: the sampled table has none of it
    df = sample_inputs(srcs, [0, 1], 7, "descent/x")
    assert not any(c.startswith("gravity_coefficients") for c in df.columns)


def test_config_checks(cfg):
    def bad(path, **changes):
        c = copy.deepcopy(cfg)
        for dotted, val in changes.items():
            node = c
            keys = dotted.split("/")
            for k in keys[:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = val
        with pytest.raises(ConfigError) as exc:
            validate_config(c)
        assert exc.value.path == path, str(exc.value)

    bad("forces.onboard.mascons", **{"forces/onboard/mascons": True})
    bad("forces.onboard.gravity_uncertainty", **{"forces/onboard/gravity_uncertainty": True})
    bad("gravity.mascons.depth_km", **{"gravity/mascons/depth_km": [300.0, 100.0]})
    bad("montecarlo.descent.error_sources.mascon_mass_scale.dims",
        **{"montecarlo/descent/error_source_overrides": {"mascon_mass_scale": {"dims": ["imbrium", "atlantis"]}}})
    bad("montecarlo.rendezvous.error_sources.mascon_position.dims",
        **{"montecarlo/rendezvous/error_source_overrides": {"mascon_position": {"dims": ["imbrium_x_m"]}}})
    bad("montecarlo.rendezvous.error_sources.gravity_coefficients.params.degree_max",
        **{"montecarlo/rendezvous/error_source_overrides": {"gravity_coefficients": {"params": {"degree_max": 1}}}})
    bad("montecarlo.descent.error_sources.gravity_coefficients.params.kaula",
        **{"montecarlo/descent/error_source_overrides": {"gravity_coefficients": {"params": {"kaula": 1.0}}}})


def test_truth_anomaly_model(cfg):
    """Which terms a mission's truth gets, and the run terms: zero draws nothing; a disabled or
    absent coefficient source no draw; one run's draw depends on its seed only; the
    ``mascon_position`` dims map to (basin, axis) whatever their order."""
    srcs = mission_error_sources(cfg, "descent")
    an = truth_anomaly(cfg, srcs, "descent")
    assert an.active and an.mascons is not None and an.coefficients.degree_max == 30
    d = an.description
    assert [b["name"] for b in d["mascons"]["basins"]] == list(an.mascons.names)
    assert set(d["coefficients"]["accel_rms_mps2"]) == {"15km", "100km", "210km"}
    k = len(an.mascons.names)
    zero = {"mascon_mass_scale": np.zeros(k), "mascon_position": np.zeros(3 * k)}
    rows, dC, dS = an.run_terms(zero, None, srcs)
    assert rows.shape == (0, 4) and dC is None
    off = [dataclasses.replace(s, enabled=False) if s.name == "gravity_coefficients" else s for s in srcs]
    assert an.run_terms(zero, seed_sequence_from_seed(5), off)[1] is None
    _, c1, s1 = an.run_terms(zero, seed_sequence_from_seed(5), srcs)
    _, c2, _ = an.run_terms(zero, seed_sequence_from_seed(5), srcs)
    _, c3, _ = an.run_terms(zero, seed_sequence_from_seed(6), srcs)
    assert c1.shape == (31, 31) and np.array_equal(c1, c2) and not np.array_equal(c1, c3)
    # position dims in another order: the same offsets per basin and axis
    psrc = next(s for s in srcs if s.name == "mascon_position")
    perm = np.random.default_rng(1).permutation(len(psrc.dims))
    srcs_p = [dataclasses.replace(s, dims=tuple(np.array(s.dims)[perm])) if s.name == "mascon_position" else s
              for s in srcs]
    an_p = truth_anomaly(cfg, srcs_p, "descent")
    pos = np.arange(3 * k, dtype=float) * 1e3
    r1, _, _ = an.run_terms({"mascon_position": pos}, None, off)
    r2, _, _ = an_p.run_terms({"mascon_position": pos[perm]}, None, off)
    assert np.array_equal(r1, r2)
    # mascons off / coefficient uncertainty off
    c = copy.deepcopy(cfg)
    c["forces"]["truth"]["mascons"] = False
    c["forces"]["truth"]["gravity_uncertainty"] = False
    assert not truth_anomaly(c, srcs, "descent").active


def test_builtin_field_has_no_basin_signal(cfg):
    """Without the data files the truth is the built-in degree-8 field: no signal above the base
    degree 8, so the mascon dispersion is inactive (a warning and the description say so), and
    the coefficient model (degrees 2..8 then) still works."""
    c = copy.deepcopy(cfg)
    c["gravity"]["truth"]["file"] = None
    c["gravity"]["truth"]["degree"] = 8
    with pytest.warns(UserWarning, match="no basin signal"):
        an = truth_anomaly(c, mission_error_sources(c, "descent"), "descent")
    assert an.mascons is None and not an.description["mascons"]["active"]
    assert an.coefficients.active and an.coefficients.degree_max == 8
    srcs = mission_error_sources(c, "descent")
    row = sample_inputs(srcs, [0], 1, "descent/x").to_dict("records")[0]
    rows, dC, _ = an.run_terms(inputs_by_source(row, srcs), seed_sequence_from_seed(1), srcs)
    assert rows.shape == (0, 4) and dC.shape == (9, 9)


def test_report_paragraph(cfg, tmp_path):
    """The report's configuration section states the anomaly: the fitted basins (a table and its
    CSV, six rows) and the coefficient model with its expected RMS; 'Off' when both switches are off."""
    import pandas as pd

    from lunarmc.analysis.report import _Doc, _gravity_anomaly_paragraph

    doc = _Doc(tmp_path / "report.md", tmp_path / "figures", tmp_path / "tables")
    doc.section(1, "configuration")
    _gravity_anomaly_paragraph(doc, cfg, {"descent", "rendezvous"})
    text = "\n".join(doc.lines)
    assert "Monte Carlo truth gravity anomaly" in text and "| imbrium |" in text
    assert "Coefficient uncertainty: 0.5 x 0.00025 / n^2" in text and "mGal at 15 km" in text
    tab = pd.read_csv(tmp_path / "tables" / "gravity_anomaly_mascons.csv")
    assert len(tab) == 6 and list(tab["basin"])[0] == "imbrium"
    c = copy.deepcopy(cfg)
    c["forces"]["truth"]["mascons"] = c["forces"]["truth"]["gravity_uncertainty"] = False
    doc2 = _Doc(tmp_path / "r2.md", tmp_path / "f2", tmp_path / "t2")
    doc2.section(1, "configuration")
    _gravity_anomaly_paragraph(doc2, c, {"descent"})
    assert any(line.startswith("Off (") for line in doc2.lines)


@pytest.mark.slow
def test_anomaly_bench_quick(tmp_path):
    """bench/anomaly.py --quick runs, checks itself (exit 0) and writes the documented layout."""
    import json
    import subprocess
    import sys

    out = tmp_path / "anomaly.json"
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "anomaly.py"), "--quick", "--json", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads(out.read_text())
    assert data["ok"] and data["self_check"]["ratio"] == pytest.approx(1.0, abs=0.12)
    assert {"nominal", "coefficients_deg30"} <= set(data["timing"])
    for v in data["timing"].values():
        assert v["ns_per_call"] > 0 and v["ratio_to_nominal"] > 0
