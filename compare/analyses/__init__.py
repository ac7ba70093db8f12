"""The paper's Section V mechanisms from stored answers: drift, projection, per-step error with its B-series
term, stiffness, global-error amplification, and their figures."""
