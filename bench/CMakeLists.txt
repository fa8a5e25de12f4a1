# Benchmarks are scripts: see bench/*.sh and docs/BENCHMARKS.md.
