"""The variant comparison table: keys matched across files, ratios to the first file."""
from __future__ import annotations

import copy
import json

from conftest import FIXTURE
from grove_study import compare


def test_ratios_and_missing_keys(tmp_path, capsys):
    with open(FIXTURE) as f:
        doc = json.load(f)
    assert doc["trace"], "the fixture needs trace records"
    other = copy.deepcopy(doc)
    for r in other["trace"]:
        r["mrays_per_s"]["median"] *= 2.0
    dropped = other["trace"].pop()
    p = tmp_path / "other.json"
    p.write_text(json.dumps(other))
    assert compare.main([f"base={FIXTURE}", f"twice={p}"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[-3:] == ["base", "twice", "twice/base"]
    body = lines[1:]
    assert len(body) == len(compare.load(str(FIXTURE)))
    assert sum(line.split()[-1] == "2.000" for line in body) == len(body) - 1
    missing = [line for line in body if line.split()[-1] == "-"]
    assert len(missing) == 1 and dropped["kernel"] in missing[0]
