"""Test-run defaults: sweeps run serially in the test process (and in the processes tests start) unless a
test asks for workers; the tests about Dask pass `workers=` / `--workers` themselves."""
import os

os.environ.setdefault("TJUDGE_WORKERS", "0")
