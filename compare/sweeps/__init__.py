"""The sweeps: the study and every command that solves a set of independent cases (scp, divert, mesh,
dispersion, adversarial, bench), each with its report, and the executor that runs their cases."""
