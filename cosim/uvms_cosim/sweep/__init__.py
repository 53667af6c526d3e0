"""Monte Carlo and parameter sweeps of the closed loop (controller FMU + plant FMU on the fmpy
master), run on Dask distributed, kept as Parquet (docs/sweeps.md).

| module | what |
|---|---|
| `spec` | the TOML spec parsed into typed, frozen values; `SpecError` names the field |
| `parameters` | the parameters' four forms (fixed, grid, drawn, tied), checked against the FMUs |
| `fields` | a TOML value read as what it must be, or `SpecError` |
| `distributions` | uniform, log-uniform, normal, log-normal (truncated), by inverse CDF |
| `variables` | the FMUs' parameters and their declared bounds |
| `plan` | the spec expanded into cases: grid x draws (Monte Carlo, LHS, Sobol), seeds, ids |
| `metrics` | the figures of `uvms_cosim.claims` as float metrics |
| `run_case` | one case (every method of its scenario) on the master, metrics and claims |
| `table` | the results table's columns |
| `engine` | batches on a LocalCluster or a scheduler, Parquet parts, resume, the final table |
| `cli` | `python -m uvms_cosim sweep` |
"""
