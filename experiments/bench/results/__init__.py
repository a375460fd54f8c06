"""Result benchmarks: the docs' success rates, bounds, comparisons and accuracies reproduced."""
