"""The tests' warm CLI (tests/cli_zygote.py) behaves as a fresh ``python -m twin``: the same files, output,
exit statuses and refusals, the working directory and the command line as given."""

from __future__ import annotations

import json
import os
import re

import conftest
import pytest
from conftest import run_cli


def fresh(*args, **kw):
    os.environ["AERO_TWIN_TEST_ZYGOTE"] = "0"
    try:
        return run_cli(*args, **kw)
    finally:
        del os.environ["AERO_TWIN_TEST_ZYGOTE"]


def test_a_run_from_the_zygote_equals_a_fresh_interpreters(tmp_path):
    if os.environ.get("AERO_TWIN_TEST_ZYGOTE") == "0":
        pytest.skip("AERO_TWIN_TEST_ZYGOTE=0: every command line gets a fresh interpreter")
    args = ("run", "--scenario", "case1", "--duration", "0.5", "--quiet")
    warm, cold = run_cli(*args, "--out", tmp_path / "w"), fresh(*args, "--out", tmp_path / "c")
    assert conftest._ZYGOTE and conftest._ZYGOTE[0].count >= 1         # the first came from the zygote
    assert warm.returncode == cold.returncode == 0, warm.stderr + cold.stderr
    def same(text, out):                 # the output directory and the wall time differ
        return re.sub(r"[0-9.]+ s wall", "T s wall", text.replace(str(tmp_path / out), "OUT"))
    assert same(warm.stdout, "w") == same(cold.stdout, "c")
    s_warm, s_cold = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("w", "c"))
    for s in (s_warm, s_cold):
        s.pop("wall_time_s")
    assert s_warm == s_cold


def test_exit_statuses_refusals_and_help_are_a_fresh_interpreters(tmp_path):
    for args in (("--version",), ("run", "--help"), ("run", "--duration", "-1", "--out", str(tmp_path / "x")),
                 ("nosuch",), ("params", "show", "nosuch")):
        warm, cold = run_cli(*args), fresh(*args)
        assert (warm.returncode, warm.stdout, warm.stderr) == (cold.returncode, cold.stdout, cold.stderr), args
    assert not (tmp_path / "x").exists()


def test_the_working_directory_and_the_command_line_are_the_given_ones(tmp_path):
    r = run_cli("run", "--duration", "0.05", "--quiet", "--out", "rel", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rel" / "summary.json").is_file()
    from twin.io.log import read_recording
    meta = read_recording(tmp_path / "rel" / "run.mcap").meta
    assert "run --duration 0.05 --quiet --out rel" in meta["command"]
