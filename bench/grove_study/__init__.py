"""grove_study: statistics, checks and report figures for grove benchmark results files.

Modules: stats (medians, CIs, Shapiro-Wilk, bootstrap ratios, series out of results files),
check (the results-file checker), report (figures and index.html) and compare (trace speed of
builds side by side). Run with PYTHONPATH=bench.
"""

# BuildConfig::ploc_radius's default: records without a radius (older files) were built with it.
DEFAULT_PLOC_RADIUS = 16


def builder_label(r: dict) -> str:
    """A record's builder, with PLOC's or H-PLOC's radius where it is not the default."""
    radius = r.get("ploc_radius", DEFAULT_PLOC_RADIUS)
    return r.get("builder") if radius == DEFAULT_PLOC_RADIUS else f"{r.get('builder')} r{radius}"
