"""grove_study: statistics, checks and report figures for grove benchmark results files.

Modules: stats (medians, CIs, Shapiro-Wilk, bootstrap ratios, series out of results files),
check (the results-file checker) and report (figures and index.html). Run with PYTHONPATH=bench.
"""
