"""Every claim of the paper's Sections III-V beside our stored measurement, with a verdict and the file
the number comes from (`python -m compare claims`). The paper's values are constants here, each with the
section or figure it is written in; ours are read from the stored results, never typed."""
