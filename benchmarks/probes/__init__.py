"""One-off measurements behind a finding: `python -m benchmarks.probes.NAME`, results in results/probes/."""
