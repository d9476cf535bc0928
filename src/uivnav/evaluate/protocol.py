"""Fixed numbers of the survey protocol (docs/design.md) that the benchmark flies by and its
report quotes: the distance budget and the paper's figures for UIVNav against BCD."""

BUDGET_DIAGONALS = 2.0  # the default distance budget, in site diagonals
# What the paper reports for UIVNav against BCD over its four oyster scenarios.
PAPER = {
    "ooi_fraction_vs_bcd": 1.36,  # "36% more oysters when traveling the same distances"
    "ooi_distance_vs_bcd": 0.71,  # "29% less oyster data"
    "path_length_vs_bcd": 0.30,  # "70% less distance"
}
