"""`python -m hexwarp.bench`: the benchmark's long-standing name for `hexwarp bench` (hexwarp.tools.bench)."""

from hexwarp.tools.bench import cli

if __name__ == "__main__":
    cli()
