"""Gravity-field readers and container (lunarmc.gravity.io).

References: the values listed in ../shared/data/SOURCES.md ("Verified") for the real
files, compared to all the digits given; round trips through files written here in
other formats; hand-made files for the error paths.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from lunarmc.constants import GM_MOON_M3PS2
from lunarmc.gravity import (
    GravityField,
    builtin_low_degree_field,
    read_gmat_cof,
    read_gravity_field,
    read_nmcs_table,
    read_shadr,
)

DATA = Path(os.environ.get("LUNARMC_DATA_DIR", Path(__file__).resolve().parents[2] / "shared" / "data"))


def data(name):
    p = DATA / name
    if not p.is_file():
        pytest.skip(f"{p} not available")
    return p


def agrees_to_given_digits(value, given):
    """True if ``value`` rounds to the decimal string ``given`` (all its digits)."""
    mant, _, exp = given.lower().partition("e")
    digits = len(mant.replace("-", "").replace(".", "").lstrip("0"))
    e10 = int(exp or 0) + (len(mant.replace("-", "").split(".")[0].lstrip("0")) - 1)
    ulp = 10.0 ** (e10 - digits + 1)
    return abs(value - float(given)) <= 0.5 * ulp * (1 + 1e-9)


# ---------------------------------------------------------------------------
# Real files against SOURCES.md "Verified"
# ---------------------------------------------------------------------------


def test_lp165p_cof():
    f = read_gravity_field(data("LP165P.cof"))
    assert f.format == "gmat_cof"
    assert f.gm_m3ps2 == 4.902801056e12
    assert f.r_ref_m == 1738000.0
    assert f.nmax == 165 and f.mmax == 165
    assert f.C[0, 0] == 1.0
    # 13 858 rows for degrees 2..165 = every (n, m) with 2 <= n <= 165 present
    assert np.count_nonzero(f.C[2:, :]) == 13858
    assert agrees_to_given_digits(f.C[2, 0], "-9.08901807506e-05")
    assert agrees_to_given_digits(f.C[2, 1], "-2.72203236159e-09")
    assert agrees_to_given_digits(f.C[2, 2], "3.46354993722e-05")
    assert agrees_to_given_digits(f.S[2, 2], "1.67294905383e-08")
    assert agrees_to_given_digits(f.C[3, 0], "-3.20359140030e-06")
    assert f.C[165, 165] == 4.41278012287e-08 and f.S[165, 165] == -1.46436247594e-08
    assert np.all(f.S[:, 0] == 0.0)
    d = f.describe()
    assert d["source"] == str(data("LP165P.cof")) and d["builtin"] is False
    assert d["degree"] == 165 and d["gm_m3ps2"] == 4.902801056e12 and d["r_ref_m"] == 1738000.0
    assert d["gm_r_from"] == "file"


@pytest.mark.parametrize(
    "name, gm_km3s2, nmax, values",
    [
        (
            "pykep_moon_jgl_150q1.csv",
            4902.801076,
            150,
            {(2, 0, "C"): "-9.09010949481e-05", (2, 2, "C"): "3.46376274208e-05",
             (2, 2, "S"): "1.4406350354e-08", (3, 0, "C"): "-3.20307167959e-06"},
        ),
        (
            "pykep_moon_glgm3_150.csv",
            4900.2800238,
            150,
            {(2, 0, "C"): "-9.0890145547641e-05", (2, 2, "C"): "3.4632091974545e-05",
             (2, 2, "S"): "2.3782997465187e-08"},
        ),
        (
            "pykep_moon_lpe_200.csv",
            4902.800238,
            200,
            {(2, 0, "C"): "-9.08990117255852e-05", (2, 2, "C"): "3.4625050209509e-05",
             (2, 2, "S"): "2.8799627495657e-08"},
        ),
    ],
)
def test_pykep_csv(name, gm_km3s2, nmax, values):
    f = read_gravity_field(data(name))
    assert f.format == "nmcs (pykep header)"
    assert f.r_ref_m == pytest.approx(1738.0e3, rel=1e-15)
    assert f.gm_m3ps2 == pytest.approx(gm_km3s2 * 1e9, rel=1e-15)
    assert f.nmax == nmax
    assert f.C[0, 0] == 1.0  # the file stores 0 for C00
    assert any("C00" in n for n in f.notes)
    for (n, m, which), v in values.items():
        assert agrees_to_given_digits(getattr(f, which)[n, m], v)


def test_gl0660b_needs_gm_and_r():
    path = data("GL0660B_80x80_noheader.grv")
    with pytest.raises(ValueError, match="GL0660B_80x80_noheader.grv"):
        read_gravity_field(path)
    with pytest.raises(ValueError, match="r_ref_m"):
        read_gravity_field(path, gm_m3ps2=4902.80030555540e9)
    f = read_gravity_field(path, gm_m3ps2=4902.80030555540e9, r_ref_m=1738.0e3)
    assert f.nmax == 80
    assert f.gm_m3ps2 == 4902.80030555540e9 and f.r_ref_m == 1738.0e3
    assert f.describe()["gm_r_from"] == "override"
    assert agrees_to_given_digits(f.C[2, 0], "-9.092250523496e-05")
    assert agrees_to_given_digits(f.C[2, 1], "1.232336842695e-10")
    assert agrees_to_given_digits(f.C[2, 2], "3.47459737791e-05")
    assert agrees_to_given_digits(f.S[2, 2], "-2.48900435163e-10")
    assert agrees_to_given_digits(f.C[3, 0], "-3.19746734926e-06")


def test_lp150q_csv_round_trip_through_whitespace_table(tmp_path):
    src = read_gravity_field(data("pykep_moon_jgl_150q1.csv"))
    out = tmp_path / "lp150q.txt"
    with open(out, "w") as fh:
        fh.write("# n m C S written by the test\n")
        for n in range(src.nmax + 1):
            for m in range(n + 1):
                fh.write(f"{n:4d} {m:4d}  {src.C[n, m]: .16e}  {src.S[n, m]: .16e}\n")
    back = read_nmcs_table(out, gm_m3ps2=src.gm_m3ps2, r_ref_m=src.r_ref_m)
    assert back.nmax == src.nmax
    assert np.array_equal(back.C, src.C) and np.array_equal(back.S, src.S)
    assert back.gm_m3ps2 == src.gm_m3ps2 and back.r_ref_m == src.r_ref_m
    # and the same accelerations (same arrays -> bit-identical)
    p = np.array([[1.75e6, 1e5, -2e5]])
    assert np.array_equal(back.truncated(30).accel(p), src.truncated(30).accel(p))


def write_shadr(path, field, nmax, norm_state=1, with_sigma=True):
    with open(path, "w") as fh:
        fh.write(
            f"{field.r_ref_m / 1e3:.16E}, {field.gm_m3ps2 / 1e9:.16E}, 1.0000000000000000E-04, "
            f"{nmax:5d}, {nmax:5d}, {norm_state:5d}, 0.0000000000000000E+00, 0.0000000000000000E+00\n"
        )
        for n in range(1, nmax + 1):
            for m in range(n + 1):
                row = f"{n:5d},{m:5d},{field.C[n, m]:23.16E},{field.S[n, m]:23.16E}"
                if with_sigma:
                    row += f",{1e-3 * abs(field.C[n, m]) + 1e-12:23.16E},{2e-3 * abs(field.S[n, m]):23.16E}"
                fh.write(row + "\n")


def test_shadr_round_trip(tmp_path):
    src = read_gmat_cof(data("LP165P.cof"), nmax=12)
    path = tmp_path / "lp165p_12.sha"
    write_shadr(path, src, 12)
    for f in (read_shadr(path), read_gravity_field(path), read_gravity_field(path.rename(tmp_path / "x.tab"))):
        assert f.format == "shadr"
        assert f.nmax == 12
        assert f.gm_m3ps2 == pytest.approx(src.gm_m3ps2, rel=1e-15)
        assert f.r_ref_m == pytest.approx(src.r_ref_m, rel=1e-15)
        assert np.array_equal(f.C, src.C) and np.array_equal(f.S, src.S)
        assert f.has_sigmas
        tri = np.tril(np.ones((13, 13), bool))
        tri[0, 0] = False
        assert np.allclose(f.sigma_C[tri], 1e-3 * np.abs(src.C[tri]) + 1e-12, rtol=1e-15, atol=0)
        assert np.allclose(f.sigma_S[tri], 2e-3 * np.abs(src.S[tri]), rtol=1e-15, atol=0)
        assert f.describe()["has_sigmas"] is True
    # without sigmas
    p2 = tmp_path / "nosig.sha"
    write_shadr(p2, src, 6, with_sigma=False)
    assert not read_shadr(p2).has_sigmas


def test_error_cases(tmp_path):
    with pytest.raises(ValueError, match="nope.cof"):
        read_gravity_field(tmp_path / "nope.cof")
    with pytest.raises(ValueError, match="degree 200 requested"):
        read_gravity_field(data("LP165P.cof"), nmax=200)
    # unparsable RECOEF row: the message names file and line
    lines = data("LP165P.cof").read_text().splitlines()[:40] + ["END"]
    bad = list(lines)
    bad[20] = bad[20][:20] + "x.xx" + bad[20][24:]
    p = tmp_path / "bad.cof"
    p.write_text("\n".join(bad) + "\n")
    with pytest.raises(ValueError, match=r"bad\.cof', line 21"):
        read_gmat_cof(p)
    # unnormalised flag
    unnorm = [ln.replace("1.00000000000000e+00", "0.00000000000000e+00") if ln.startswith("POTFIELD") else ln
              for ln in lines]
    p = tmp_path / "unnorm.cof"
    p.write_text("\n".join(unnorm) + "\n")
    with pytest.raises(ValueError, match="unnorm.cof.*unnormalised"):
        read_gmat_cof(p)
    # D exponents parse like E exponents
    p = tmp_path / "d.cof"
    p.write_text("\n".join(ln.replace("e-", "D-").replace("e+", "D+") for ln in lines) + "\n")
    f_d, f_e = read_gmat_cof(p, nmax=5), read_gmat_cof(data("LP165P.cof"), nmax=5)
    assert np.array_equal(f_d.C, f_e.C) and np.array_equal(f_d.S, f_e.S)
    # the header says 165 but the rows stop at degree 7: used to its full degree the file is
    # incomplete, an error naming the first missing coefficient (not a field of zeros)
    with pytest.raises(ValueError, match=r"d\.cof'.*missing, first n=8 m=0"):
        read_gmat_cof(p)
    # table: bad row, line number reported
    p = tmp_path / "t.txt"
    p.write_text("2 0 -9e-5 0\n2 1 1e-9\n")
    with pytest.raises(ValueError, match=r"t\.txt', line 2"):
        read_nmcs_table(p, gm_m3ps2=4.9e12, r_ref_m=1738e3)
    p.write_text("2 3 -9e-5 0\n")
    with pytest.raises(ValueError, match="0 <= m <= n"):
        read_nmcs_table(p, gm_m3ps2=4.9e12, r_ref_m=1738e3)
    # SHADR unnormalised
    src = read_gmat_cof(data("LP165P.cof"), nmax=4)
    p = tmp_path / "u.sha"
    write_shadr(p, src, 4, norm_state=0)
    with pytest.raises(ValueError, match="u.sha.*unnormalised"):
        read_shadr(p)
    with pytest.raises(ValueError, match="format"):
        read_gravity_field(data("LP165P.cof"), format="egm")


def test_stk_grv_header(tmp_path):
    src = read_gmat_cof(data("LP165P.cof"), nmax=5)
    p = tmp_path / "small.grv"
    with open(p, "w") as fh:
        fh.write("stk.v.4.3\nBEGIN Gravity\n Model LP\n Degree 5\n Order 5\n Gm 4.902801056e12\n")
        fh.write(" RefDistance 1738000.0\n Normalized Yes\nBEGIN Coefficients\n")
        for n in range(2, 6):
            for m in range(n + 1):
                fh.write(f" {n} {m} {src.C[n, m]:.16e} {src.S[n, m]:.16e}\n")
        fh.write("END Coefficients\nEND Gravity\n")
    f = read_gravity_field(p)
    assert f.gm_m3ps2 == 4.902801056e12 and f.r_ref_m == 1738000.0 and f.nmax == 5
    assert np.array_equal(f.C, src.C) and np.array_equal(f.S, src.S)
    p.write_text(p.read_text().replace("Normalized Yes", "Normalized No"))
    with pytest.raises(ValueError, match="small.grv"):
        read_gravity_field(p)


def test_builtin_field_is_lp165p_to_degree_8():
    b = builtin_low_degree_field()
    assert b.builtin and b.nmax == 8
    assert b.gm_m3ps2 == GM_MOON_M3PS2 == 4902.800066e9 and b.r_ref_m == 1738e3
    d = b.describe()
    assert d["builtin"] is True and d["source"] == "builtin" and "built-in default" in d["notes"][0]
    assert "builtin-deg8" in d["name"]
    path = DATA / "LP165P.cof"
    if path.is_file():
        lp = read_gmat_cof(path, nmax=8)
        assert np.array_equal(b.C, lp.C) and np.array_equal(b.S, lp.S)
    assert builtin_low_degree_field(4).nmax == 4
    with pytest.raises(ValueError):
        builtin_low_degree_field(9)


def test_truncation_and_container():
    f = read_gmat_cof(data("LP165P.cof"))
    t = f.truncated(20, 10)
    assert t.C.shape == (21, 21) and t.nmax == 20 and t.mmax == 10
    assert np.all(t.C[:, 11:] == 0.0) and np.array_equal(t.C[:, :11], f.C[:21, :11])
    assert t.describe()["order"] == 10 and t.describe()["file_degree"] == 165
    with pytest.raises(ValueError):
        t.truncated(21)
    with pytest.raises(ValueError):
        f.truncated(10, 11)
    with pytest.raises(ValueError):  # read-only: a frozen field cannot be modified in place
        t.C[2, 0] = 0.0
    # GM/R override recorded
    o = read_gravity_field(data("LP165P.cof"), gm_m3ps2=4902.800066e9, nmax=4)
    assert o.gm_m3ps2 == 4902.800066e9 and o.describe()["gm_r_from"] == "override"
    assert any("overridden" in n for n in o.notes)
    # evaluation helpers match the kernels' point mass at degree 0
    p = np.array([[1.8e6, 2e5, -3e5], [0.0, 0.0, 1.9e6]])
    r = np.linalg.norm(p, axis=1)
    a0 = f.truncated(0).accel(p)
    assert np.allclose(a0, -f.gm_m3ps2 * p / r[:, None] ** 3, rtol=1e-15, atol=0)
    assert np.allclose(f.truncated(0).potential(p), f.gm_m3ps2 / r, rtol=1e-15, atol=0)
    a, g = f.truncated(10).accel_grad(p)
    assert np.allclose(a, f.truncated(10).accel(p), rtol=1e-13, atol=0)
    assert np.allclose(g, np.transpose(g, (0, 2, 1)), rtol=0, atol=0)
    with pytest.raises(ValueError):
        GravityField("x", -1.0, 1.0, np.eye(3), np.zeros((3, 3)), 2, "test")


def test_perturbed_by_sigmas_and_kaula(tmp_path):
    src = read_gmat_cof(data("LP165P.cof"), nmax=40)
    path = tmp_path / "s.sha"
    write_shadr(path, src, 40)
    f = read_shadr(path)
    rng = np.random.default_rng(12)
    p = f.perturbed(rng)
    tri = np.tril(np.ones((41, 41), bool))
    tri[:2, :] = False
    z = ((p.C - f.C)[tri] / f.sigma_C[tri])
    # ~ 858 standard normal draws: std within +-10 % (~3 sigma of the sample std)
    assert abs(np.std(z) - 1.0) < 0.1
    assert np.all(p.C[:2] == f.C[:2])
    with pytest.raises(ValueError, match="no formal sigmas"):
        src.perturbed(rng)
    k = src.perturbed(np.random.default_rng(5), kaula_k=2.5e-4)
    n = np.arange(41)[:, None] * np.ones((1, 41))
    zk = ((k.C - src.C)[tri] / (2.5e-4 / n[tri] ** 2))
    assert abs(np.std(zk) - 1.0) < 0.1
    assert np.all(k.S[:, 0] == 0.0)
