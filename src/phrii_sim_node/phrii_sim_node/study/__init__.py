"""Many runs of the same engine as one study: a study file listing units (a gap
run on one session, a design on one map, a power plan, a strap-study cell, a synthetic
null-suite session), run as Dask tasks with one result file per unit, and summarised.

Between ``gap``/``design`` and ``cli``: this layer knows units, results and Dask, not the
tools; ``cli.units`` runs a unit through the tool's own entry point and is handed to the
runner (see ``docs/batch.md``).
"""
