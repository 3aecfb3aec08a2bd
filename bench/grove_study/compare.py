"""Trace speed of builds side by side: one table of median Mrays/s per scene, tree, ray type and
kernel, each build's column also as a ratio to the first.

    python3 -m bench.grove_study.compare base=bench.json fma=bench-fma.json ...

Standard library only, so that it runs on the device machine after `scripts/gpu-check variants`.
A record's key is (scene, builder, ray type, mode, ray order, kernel); runs of the same key in
one file keep the last. Files that lack a key show a dash there.
"""
from __future__ import annotations

import json
import sys

from . import builder_label


def load(path: str) -> dict[tuple, float]:
    with open(path) as f:
        doc = json.load(f)
    out: dict[tuple, float] = {}
    for r in doc.get("trace", []):
        key = (r.get("scene"), builder_label(r), r.get("ray_type"), r.get("mode"), r.get("ray_order", "unsorted"),
               r.get("kernel"))
        out[key] = float(r["mrays_per_s"]["median"])
    return out


def table(named: list[tuple[str, dict[tuple, float]]]) -> str:
    keys = sorted({k for _, d in named for k in d}, key=lambda k: tuple(str(x) for x in k))
    head = ["scene", "tree", "rays", "mode", "kernel"] + [n for n, _ in named] + [f"{n}/{named[0][0]}" for n, _ in named[1:]]
    rows = [head]
    for k in keys:
        vals = [d.get(k) for _, d in named]
        base = vals[0]
        row = [str(k[0]), str(k[1]), str(k[2]), f"{k[3]}{'' if k[4] == 'unsorted' else ' ' + str(k[4])}", str(k[5])]
        row += ["-" if v is None else f"{v:.1f}" for v in vals]
        row += ["-" if v is None or not base else f"{v / base:.3f}" for v in vals[1:]]
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) if i < 5 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
                     for r in rows)


def main(argv: list[str]) -> int:
    if not argv or any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        return 0 if argv else 2
    named = []
    for a in argv:
        name, _, path = a.rpartition("=")
        named.append((name or path, load(path)))
    print(table(named))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
