"""Studies made of many runs: the Dask batch runner (``parallel``), the paper's
reproduction with its claims (``reproduce``), its Table 2 (``table2``),
parameter sweeps (``sweep``), side-by-side comparisons (``compare``) and Optuna
studies (``tune``)."""
