"""The pipeline: presets, seeds, result files and their provenance, fingerprints, the stage graph and runner.

config (presets: the one place sizes live), seeding (one seeding function, ``SeedSequence.spawn``), results
(atomic writes, manifests), fingerprint (what cached work depends on), parallel (task splitting and backends)
< stages (the stage graph and its keys) < runner (``python -m colalib.pipeline``), notebook (what every stage
notebook does first and last). The lowest layer: it imports nothing else of ``colalib``.
"""
