"""The report generator on the fixture: every expected figure and index.html are written."""
from __future__ import annotations

import copy
import json
import os
import subprocess
import sys

import pytest

from conftest import BENCH, FIXTURE
from grove_study import report

EXPECTED = [
    "stages-lbvh-baseline-30.png", "stages-lbvh-fused-30.png", "stages-sah-30.png",
    "variants.png",
    *[f"scaling-{s}-lbvh-{v}-30.png" for s in ("terrain_3000", "terrain_12000", "hairball_3000", "hairball_12000")
      for v in ("baseline", "fused")],
    "kernels-stack-same.png", "kernels-stack-fresh.png", "kernels-stackless-same.png", "kernels-stackless-fresh.png",
    "kernels-stack-same-sorted.png",
    "throughput.png", "qq.png", "peers.png", "python-peers.png",
]


@pytest.fixture(scope="module")
def with_peer(tmp_path_factory) -> str:
    """The fixture plus a peer file naming one of its scenes, so the peers figure has data."""
    with open(FIXTURE) as f:
        doc = json.load(f)
    peer = copy.deepcopy(doc)
    peer["meta"]["tool"] = "other"
    one = {"median": 5.0, "ci_low": 5.0, "ci_high": 5.0, "n": 1, "ci_exact": False, "samples": [5.0]}
    peer["build"] = [{"peer": "other", "scene": "terrain:3000", "total_ms": one}]
    peer["trace"] = [{"peer": "other", "scene": "terrain:3000", "ray_type": "ao", "mode": "same", "mrays_per_s": one}]
    del peer["meta"]["study"]
    p = tmp_path_factory.mktemp("peer") / "peer.json"
    p.write_text(json.dumps(peer))
    return str(p)


@pytest.fixture(scope="module")
def python_peer(tmp_path_factory) -> str:
    """A file as bench/python_vs_*.py writes it."""
    rows = [dict(engine=e, rays=t, n=1000, ms=ms, mrays=1000 / ms / 1e3)
            for e, ms in (("grove packed", 0.5), ("peer", 1.0)) for t in ("primary", "ao")]
    doc = dict(tool="bench/python_vs_peer.py", commit="0" * 40, date="2026-01-01T00:00:00Z", device="cpu",
               protocol=dict(repeat=3, warmup=1), scenes=[dict(scene="terrain:3000", rows=rows)])
    p = tmp_path_factory.mktemp("pypeer") / "python-peer.json"
    p.write_text(json.dumps(doc))
    return str(p)


@pytest.fixture(scope="module")
def made(tmp_path_factory, with_peer, python_peer):
    out = tmp_path_factory.mktemp("report")
    figures = report.make_report([str(FIXTURE), with_peer, python_peer], out)
    return out, figures


def test_every_figure_written(made):
    out, figures = made
    names = [n for n, _ in figures]
    for name in EXPECTED:
        assert name in names, name
        assert (out / name).stat().st_size > 5000, name
    assert sorted(p.name for p in out.glob("*.png")) == sorted(names)


def test_index_lists_figures_and_tables(made):
    out, figures = made
    index = (out / "index.html").read_text()
    for name, _ in figures:
        assert f"src='{name}'" in index
    for heading in ("Builds", "Traversal", "Kernel speed-ups", "Peers", "Shapiro p", "bootstrap CI",
                    "Best kernel of each family", "stackless / stack"):
        assert heading in index, heading
    assert "stackless_hapala" in index and "over" in index


def test_figures_only_with_data(tmp_path):
    """A build-only file makes no kernel figures; a trace-only one no build figures."""
    with open(FIXTURE) as f:
        doc = json.load(f)
    builds = dict(doc, trace=[])
    builds["meta"] = dict(doc["meta"])
    del builds["meta"]["study"]
    p = tmp_path / "builds.json"
    p.write_text(json.dumps(builds))
    names = [n for n, _ in report.make_report([str(p)], tmp_path / "b")]
    assert not [n for n in names if n.startswith("kernels-") or n == "peers.png"]
    assert "throughput.png" in names
    traces = dict(builds, build=doc["build"][:0], trace=doc["trace"])
    p2 = tmp_path / "traces.json"
    p2.write_text(json.dumps(traces))
    names = [n for n, _ in report.make_report([str(p2)], tmp_path / "t")]
    assert not [n for n in names if n.startswith(("stages-", "scaling-", "variants", "throughput"))]
    assert "kernels-stack-same.png" in names


def test_kernel_families():
    assert report.kernel_family("aila_speculative") == "stack"
    assert report.kernel_family("core_stack") == "stack"
    assert report.kernel_family("stackless_sp_tex") == "stackless"
    assert report.kernel_family("core_stackless") == "stackless"
    assert report.kernel_family("ylitie_cwbvh") == "wide"
    # warp packets go by their state: a packet stack, or stackless
    assert report.kernel_family("gunther_packet") == "stack"
    assert report.kernel_family("stackless_binder_packet") == "stackless"
    assert report.kernel_family("stack_bvh4") == "wide"
    assert report.kernel_family("aila_bvh4_ww") == "wide"
    assert report.kernel_family("aila_while_while") == "stack"
    assert report.kernel_family("brute_force") == "other"


def run_module(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(BENCH), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "grove_study.report", *args], env=env, cwd=cwd,
                          capture_output=True, text=True)


def test_module_entry_point_and_errors(tmp_path):
    r = run_module(str(tmp_path / "missing.json"), "-o", str(tmp_path / "x"))
    assert r.returncode == 1 and "error" in r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "grove-results", "schema_version": 1}))
    r = run_module(str(bad), "-o", str(tmp_path / "y"))
    assert r.returncode == 1 and "fails the results check" in r.stderr


def test_grove_report_cli(grove_bin, tmp_path):
    r = subprocess.run([grove_bin, "report", str(FIXTURE), "-o", str(tmp_path / "rep"), "--title", "fixture"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rep" / "index.html").exists()
    assert "<title>fixture</title>" in (tmp_path / "rep" / "index.html").read_text()
    r = subprocess.run([grove_bin, "report", str(tmp_path / "missing.json"), "-o", str(tmp_path / "rep2")],
                       capture_output=True, text=True)
    assert r.returncode == 1  # the Python exit code, passed on
    r = subprocess.run([grove_bin, "report"], capture_output=True, text=True)
    assert r.returncode == 2


def test_traces_on_two_trees(tmp_path, fixture_doc):
    """Kernels traced on the LBVH and the SAH tree are separate series, labelled by tree."""
    doc = copy.deepcopy(fixture_doc)
    del doc["meta"]["study"]
    doc["trace"] += [dict(copy.deepcopy(t), builder="sah") for t in doc["trace"]]
    p = tmp_path / "trees.json"
    p.write_text(json.dumps(doc))
    data = report.Data([(str(p), doc)])
    assert data.multi_tree
    assert data.kernel_label(doc["trace"][-1]) == f"{doc['trace'][-1]['kernel']} [sah]"
    report.make_report([str(p)], tmp_path / "r")
    index = (tmp_path / "r" / "index.html").read_text()
    assert "stack [sah]" in index and "stack [lbvh]" in index


def test_sbvh_parameters_keep_trees_apart(tmp_path, fixture_doc):
    """SBVH trees of different reference budgets or leaf sizes are separate series: a record
    without a budget is older, from when the budget was 1."""
    from grove_study import builder_label

    assert builder_label({"builder": "sbvh"}) == "sbvh b1"
    assert builder_label({"builder": "sbvh", "sbvh_budget": 3.0, "sbvh_alpha": 9.999999747378752e-06,
                          "leaf_size": 4}) == "sbvh"
    assert builder_label({"builder": "sbvh", "sbvh_budget": 5.0, "sbvh_alpha": 1e-3, "leaf_size": 8}) == \
        "sbvh b5 a0.001 leaf 8"
    assert builder_label({"builder": "ploc", "ploc_radius": 8, "leaf_size": 4}) == "ploc r8"
    assert builder_label({"builder": "lbvh"}) == "lbvh"
    doc = copy.deepcopy(fixture_doc)
    del doc["meta"]["study"]
    old = [dict(copy.deepcopy(t), builder="sbvh") for t in doc["trace"]]
    new = [dict(copy.deepcopy(t), builder="sbvh", sbvh_budget=3.0, leaf_size=4) for t in doc["trace"]]
    doc["trace"] = old + new
    p = tmp_path / "budgets.json"
    p.write_text(json.dumps(doc))
    data = report.Data([(str(p), doc)])
    assert data.multi_tree
    assert len({report.trace_key(r) for r in data.traces}) == len(old) + len(new)
    assert data.kernel_label(new[0]) == f"{new[0]['kernel']} [sbvh]"
    assert data.kernel_label(old[0]) == f"{old[0]['kernel']} [sbvh b1]"
