"""grove_study: statistics, checks and report figures for grove benchmark results files.

Modules: stats (medians, CIs, Shapiro-Wilk, bootstrap ratios, series out of results files),
check (the results-file checker), report (figures and index.html) and compare (trace speed of
builds side by side). Run with PYTHONPATH=bench.
"""

# BuildConfig::ploc_radius's default: records without a radius (older files) were built with it.
DEFAULT_PLOC_RADIUS = 16
# BuildConfig's leaf size and SBVH parameters. Records name them since 2026-12-24 08:52 UTC; an
# SBVH record without a budget is older, from when the budget was 1 (the default until 10:15).
DEFAULT_LEAF_SIZE = 4
DEFAULT_SBVH_BUDGET = 3.0
UNNAMED_SBVH_BUDGET = 1.0
DEFAULT_SBVH_ALPHA = 1e-5


def builder_label(r: dict) -> str:
    """A record's builder, with the parameters where they are not the defaults: PLOC's or H-PLOC's
    radius (r16), the SBVH's reference budget (b1) and overlap threshold (a0.001), the leaf
    size (leaf 8). Records of different trees then never share a report cell."""
    b = r.get("builder")
    parts = [str(b)]
    radius = r.get("ploc_radius", DEFAULT_PLOC_RADIUS)
    if radius != DEFAULT_PLOC_RADIUS:
        parts.append(f"r{radius}")
    if b == "sbvh":
        budget = r.get("sbvh_budget", UNNAMED_SBVH_BUDGET)
        if abs(budget - DEFAULT_SBVH_BUDGET) > 1e-6:
            parts.append(f"b{budget:g}")
        alpha = r.get("sbvh_alpha", DEFAULT_SBVH_ALPHA)
        if abs(alpha - DEFAULT_SBVH_ALPHA) > 1e-6 * DEFAULT_SBVH_ALPHA:  # the records hold float32
            parts.append(f"a{alpha:.3g}")
    leaf = r.get("leaf_size", DEFAULT_LEAF_SIZE)
    if leaf != DEFAULT_LEAF_SIZE:
        parts.append(f"leaf {leaf}")
    return " ".join(parts)
