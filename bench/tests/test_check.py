"""The results checker: the fixture passes, broken files fail, committed results pass."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from conftest import FIXTURE, ROOT
from grove_study import check


def write(tmp_path: Path, doc: dict, name: str = "r.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def test_fixture_passes():
    assert check.check_file(FIXTURE) == []


def test_schema_violation(tmp_path, fixture_doc):
    doc = copy.deepcopy(fixture_doc)
    del doc["build"][0]["total_ms"]
    doc["trace"][0]["mode"] = "warm"
    errs = check.check_file(write(tmp_path, doc))
    assert any("total_ms" in e for e in errs)
    assert any("warm" in e for e in errs)


def test_wrong_version(tmp_path, fixture_doc):
    doc = dict(fixture_doc, schema_version=2)
    assert check.check_file(write(tmp_path, doc))


def test_stats_must_match_samples(tmp_path, fixture_doc):
    doc = copy.deepcopy(fixture_doc)
    doc["build"][0]["total_ms"]["median"] *= 1.0000001
    doc["trace"][1]["mrays_per_s"]["ci_exact"] = not doc["trace"][1]["mrays_per_s"]["ci_exact"]
    errs = check.check_file(write(tmp_path, doc))
    assert any("build[0]" in e and "median" in e for e in errs)
    assert any("trace[1]" in e and "ci_exact" in e for e in errs)


def test_extra_stats_field_rejected(tmp_path, fixture_doc):
    doc = copy.deepcopy(fixture_doc)
    doc["trace"][0]["ms"]["mean"] = 1.0
    assert check.check_file(write(tmp_path, doc))


def test_study_counts(tmp_path, fixture_doc):
    doc = copy.deepcopy(fixture_doc)
    doc["build"].pop()
    errs = check.check_file(write(tmp_path, doc))
    assert any("meta.study" in e for e in errs)


def test_cut_off_parts(tmp_path, fixture_doc):
    # Only the last part of an incomplete study may be cut off, and meta.complete must agree.
    doc = copy.deepcopy(fixture_doc)
    doc["meta"]["study"]["parts"][-1]["complete"] = False
    assert check.check_file(write(tmp_path, doc))  # cut off, yet the study says complete
    doc["meta"]["study"]["complete"] = False
    doc["meta"]["complete"] = False
    assert check.check_file(write(tmp_path, doc)) == []
    doc["meta"]["complete"] = True
    assert any("meta.complete" in e for e in check.check_file(write(tmp_path, doc)))
    doc["meta"]["complete"] = False
    doc["meta"]["study"]["parts"][0]["complete"] = False
    assert any("incomplete" in e for e in check.check_file(write(tmp_path, doc)))


def test_main_exit_codes(tmp_path, fixture_doc, capsys):
    assert check.main([str(FIXTURE)]) == 0
    assert check.main([str(FIXTURE), str(tmp_path / "missing.json")]) == 1


COMMITTED = sorted(p for d in ("bench/results", "bench/peers", "docs/results") for p in (ROOT / d).rglob("*.json"))


@pytest.mark.parametrize("path", COMMITTED or [None], ids=lambda p: str(p.relative_to(ROOT)) if p else "none")
def test_committed_results(path):
    """Every results file committed to the repository passes the checker."""
    if path is None:
        pytest.skip("no committed results files yet")
    assert check.check_file(path) == []


def test_python_comparison_files(tmp_path):
    """Files of bench/python_vs_*.py: provenance present, mrays = n / ms, malformed rows reported."""
    row = {"engine": "grove", "rays": "primary", "n": 1000, "ms": 2.0, "mrays": 0.5}
    doc = {"tool": "bench/python_vs_peer.py", "commit": "0" * 40, "date": "2026-01-01T00:00:00Z", "device": "cpu",
           "protocol": {}, "scenes": [{"scene": "s", "rows": [row]}]}
    assert check.check_file(write(tmp_path, doc)) == []
    bad = dict(doc, scenes=[{"scene": "s", "rows": [dict(row, mrays=5.0), "x"]}, 3])
    del bad["commit"]
    errs = check.check_file(write(tmp_path, bad))
    assert any("commit" in e for e in errs)
    assert any("mrays is not n / ms" in e for e in errs)
    assert any("rows/1: not an object" in e for e in errs)
    assert any("scenes/1: no rows" in e for e in errs)
