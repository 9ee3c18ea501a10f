"""Parameter sets: built-ins with sources, TOML round trip, and every refusal naming file and field."""

from __future__ import annotations


import numpy as np
import pytest

from twin.core import params
from twin.core.errors import UserError


@pytest.mark.parametrize("name", params.BUILTIN)
def test_builtin_sets_load_with_a_source_for_every_number(name):
    p = params.load(name)
    for k in params.FIELDS:
        assert p.sources.get(k), f"{name}.{k} has no source"
    assert np.linalg.det(p.K) != 0


def test_paper_set_restores_the_lost_decimal_points():
    p = params.load("paper")
    assert p.Dp == pytest.approx(0.0071) and p.Dy == pytest.approx(0.022)
    assert "00071" in p.sources["Dp"] and "0022" in p.sources["Dy"]
    assert p.Ksp == 0.0


def test_estimated_differs_from_paper_only_in_thrust_gains():
    a, b = params.load("paper").values(), params.load("estimated").values()
    differ = {k for k in params.FIELDS if a[k] != b[k]}
    assert differ == {"Kpp", "Kpy", "Kyp", "Kyy"}
    assert b["Kpp"] == 0.0008 and b["Kpy"] == 0.00046 and b["Kyp"] == -0.0014 and b["Kyy"] == 0.0028


def test_quanser_set_has_the_stiffness_the_paper_lacks():
    q = params.load("quanser")
    assert q.Ksp == pytest.approx(0.037463) and q.Kpy == pytest.approx(0.0021)


def test_authority_is_what_notes_md_computes():
    p = params.load("paper")
    assert p.authority[0] == pytest.approx(24 * (0.0011 + 0.0007))
    assert p.authority[1] == pytest.approx(24 * (0.0027 + 0.0022))


@pytest.mark.parametrize("name", params.BUILTIN)
def test_toml_round_trip(tmp_path, name):
    p = params.load(name)
    path = tmp_path / "set.toml"
    params.save(p, path)
    q = params.load(path)
    assert q.values() == p.values() and q.sources == p.sources and q.name == p.name


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def _base_text(**override):
    vals = params.load("paper").values()
    vals.update(override)
    body = "\n".join(f"{k} = {v}" for k, v in vals.items() if v is not None)
    return f'name = "x"\n[values]\n{body}\n'


@pytest.mark.parametrize("text, field", [
    (_base_text(Jp=None), "values.Jp"),                       # missing key
    (_base_text() + "bogus = 1\n", "values.bogus"),          # unknown key
    (_base_text(m='"heavy"'), "values.m"),                    # wrong type
    (_base_text(Dp="nan"), "Dp"),                             # NaN
    (_base_text(m=0.0), "'m'"),                               # non-positive mass
    (_base_text(Jy=-0.01), "'Jy'"),                           # non-positive inertia
    (_base_text(Kpp=0.001, Kpy=0.002, Kyp=0.001, Kyy=0.002), "singular"),
    (_base_text(v_max=0), "'v_max'"),                          # non-positive voltage limit
    ("[values\n", "not valid TOML"),
])
def test_bad_files_are_refused_with_file_and_field(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(UserError) as exc:
        params.load(path)
    msg = str(exc.value)
    assert str(path) in msg and field in msg
    assert msg.count("\n") == 0


def test_unknown_name_is_refused():
    with pytest.raises(UserError, match="neither a built-in"):
        params.load("nonexistent-set")


def test_cli_params_show_check_and_refusal(cli, tmp_path):
    r = cli("params", "show", "paper")
    assert r.returncode == 0 and "Dp" in r.stdout and "00071" in r.stdout
    good = tmp_path / "good.toml"
    assert cli("params", "save", "quanser", "-o", good).returncode == 0
    r = cli("params", "check", good)
    assert r.returncode == 0 and "valid" in r.stdout
    bad = _write(tmp_path, _base_text(m=-1.0))
    r = cli("params", "check", bad)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and str(bad) in r.stderr and "'m'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
