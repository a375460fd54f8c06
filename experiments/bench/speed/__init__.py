"""Speed and memory benchmarks: wall time, throughput, peak memory against their targets."""
