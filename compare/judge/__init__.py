"""How one answer is judged: open-loop replay, the optimality and drift checks, the best-known references,
and an answer's distance to its own KKT point."""
