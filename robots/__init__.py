"""The packaged robot files (URDFs and their descriptions, README.md), installed as the
``hexwarp_robots`` package (pyproject.toml) so that a wheel carries them; ``hexwarp.robot`` finds
them through importlib.resources. Nothing to import here."""
