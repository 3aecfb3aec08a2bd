"""Checks results files: the JSON Schema (bench/results.schema.json), then what a schema can't say.

    python3 -m grove_study.check RESULTS.json...      (PYTHONPATH=bench)

Beyond the schema it recomputes every stats object from its samples with grove_study.stats and
requires the C++ numbers to be the same bit for bit (so the two implementations of the
Le Boudec CI cannot drift apart), and checks the derived fields (Mtri/s, Mrays/s from ms, the
study's record counts). Exit code 0 when every file passes, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import stats

SCHEMA_PATH = Path(__file__).resolve().parent.parent / "results.schema.json"


def load_schema() -> dict:
    with open(SCHEMA_PATH) as f:
        return json.load(f)


def _close(a: float, b: float, rel: float = 1e-9) -> bool:
    return math.isclose(a, b, rel_tol=rel, abs_tol=1e-12)


def check_stats(st: dict, where: str, peer: bool) -> list[str]:
    """A stats object must be what summarize() makes of its samples (peer figures: only n)."""
    errs = []
    if st["n"] != len(st["samples"]):
        errs.append(f"{where}: n = {st['n']} but {len(st['samples'])} samples")
    if peer:
        return errs
    want = stats.summarize(st["samples"])
    for k in ("median", "ci_low", "ci_high", "ci_exact"):
        if st[k] != getattr(want, k):
            errs.append(f"{where}.{k}: file has {st[k]!r}, recomputed {getattr(want, k)!r}")
    if st["n"] and not st["ci_low"] <= st["median"] <= st["ci_high"]:
        errs.append(f"{where}: median {st['median']} outside [{st['ci_low']}, {st['ci_high']}]")
    return errs


def check_semantics(doc: dict) -> list[str]:
    errs = []
    for i, b in enumerate(doc.get("build", [])):
        w = f"build[{i}] ({b.get('scene')})"
        peer = "peer" in b
        errs += check_stats(b["total_ms"], w + ".total_ms", peer)
        for name, st in b.get("stages_ms", {}).items():
            errs += check_stats(st, f"{w}.stages_ms.{name}", peer)
        med = b["total_ms"]["median"]
        if not peer and med > 0 and not _close(b["mtris_per_s"], b["triangles"] / med / 1e3):
            errs.append(f"{w}.mtris_per_s: {b['mtris_per_s']} is not triangles / total median")
    for i, t in enumerate(doc.get("trace", [])):
        w = f"trace[{i}] ({t.get('scene')} {t.get('ray_type')} {t.get('kernel', t.get('peer'))})"
        peer = "peer" in t
        errs += check_stats(t["mrays_per_s"], w + ".mrays_per_s", peer)
        if peer:
            continue
        errs += check_stats(t["ms"], w + ".ms", peer)
        ms, mr = t["ms"]["samples"], t["mrays_per_s"]["samples"]
        if len(ms) != len(mr):
            errs.append(f"{w}: {len(ms)} ms samples but {len(mr)} Mrays/s samples")
        else:
            for k, (a, b) in enumerate(zip(ms, mr)):
                if a > 0 and not _close(b, t["rays"] / a / 1e3):
                    errs.append(f"{w}.mrays_per_s.samples[{k}] is not rays / ms")
                    break
    study = doc.get("meta", {}).get("study")
    if study:
        names = [p["name"] for p in study["parts"]]
        for kind in ("build", "trace"):
            want = sum(p[f"{kind}_records"] for p in study["parts"])
            got = [r for r in doc.get(kind, []) if "peer" not in r]
            if want != len(got):
                errs.append(f"meta.study: parts count {want} {kind} records, the file has {len(got)}")
            for i, r in enumerate(got):
                if r.get("part") not in names:
                    errs.append(f"{kind}[{i}].part: {r.get('part')!r} is not a part of the study ({', '.join(names)})")
        # Only the last part can be cut off, and a complete study has no cut-off part.
        cut = [k for k, p in enumerate(study["parts"]) if p.get("complete") is False]
        if cut and (cut != [len(study["parts"]) - 1] or study["complete"]):
            errs.append(f"meta.study: part(s) {', '.join(study['parts'][k]['name'] for k in cut)} incomplete"
                        f" in a study marked complete={study['complete']}, or not the last part")
        if "complete" in doc.get("meta", {}) and doc["meta"]["complete"] != study["complete"]:
            errs.append("meta.complete differs from meta.study.complete")
    return errs


def check_python_comparison(doc: dict) -> list[str]:
    """The files of bench/python_vs_*.py (grove's Python path against a peer package): not the
    study schema, but the same provenance (commit, date, device) and rows that add up."""
    errs = [f"(top): missing {k!r}" for k in ("tool", "commit", "date", "device", "protocol", "scenes")
            if k not in doc]
    scenes = doc.get("scenes", [])
    if not isinstance(scenes, list):
        return errs + ["scenes: not a list"]
    for i, sc in enumerate(scenes):
        rows = sc.get("rows") if isinstance(sc, dict) else None
        if not isinstance(rows, list) or not rows:
            errs.append(f"scenes/{i}: no rows")
            continue
        for j, r in enumerate(rows):
            if not isinstance(r, dict):
                errs.append(f"scenes/{i}/rows/{j}: not an object")
                continue
            for k in ("engine", "rays", "n", "ms", "mrays"):
                if k not in r:
                    errs.append(f"scenes/{i}/rows/{j}: missing {k!r}")
            if all(k in r for k in ("n", "ms", "mrays")) and not (
                    r["ms"] > 0 and _close(r["mrays"], r["n"] / r["ms"] / 1e3, 1e-6)):
                errs.append(f"scenes/{i}/rows/{j}: mrays is not n / ms")
    return errs


def check_file(path: str | Path) -> list[str]:
    """Every problem found in one results file (empty when it passes)."""
    try:
        import jsonschema
    except ImportError:  # pragma: no cover - make python-deps installs it
        return ["jsonschema is not installed (run make python-deps)"]
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        return [f"cannot read: {e}"]
    if str(doc.get("tool", "")).startswith("bench/python_vs_"):
        return check_python_comparison(doc)
    validator = jsonschema.Draft202012Validator(load_schema())
    errs = [f"{'/'.join(str(p) for p in e.absolute_path) or '(top)'}: {e.message}"
            for e in sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path)))]
    if errs:
        return errs[:50]
    return check_semantics(doc)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="grove_study.check", description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="results files")
    args = ap.parse_args(argv)
    bad = 0
    for p in args.results:
        errs = check_file(p)
        if errs:
            bad += 1
            print(f"FAIL {p}", file=sys.stderr)
            for e in errs:
                print(f"  {e}", file=sys.stderr)
        else:
            with open(p) as f:
                doc = json.load(f)
            if "build" in doc:
                print(f"ok {p}: {len(doc['build'])} build and {len(doc['trace'])} trace records")
            else:
                print(f"ok {p}: a {doc.get('tool')} comparison")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
