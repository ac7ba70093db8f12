"""Onboard export: one transcription's SCP guidance as a self-contained C program (`python -m compare export`).

The exported program mirrors one Python variant, PTR (`scvx/models/ptr.py`, the `ptr` recipe) on the
qoco-custom conic back-end, step for step:

* `plan.py`     what the C side needs, computed once in Python: sizes, bounds, scales, penalty weights, and
                the subproblem's data as index maps (where each Jacobian entry, offset, bound and thrust
                direction lands in QOCO's arrays), read off the Python subproblem itself and checked
                against it;
* `csource.py`  the C project: the problem's numbers and the index maps as static arrays, the CasADi
                derivative functions (`Function.generate`), the QOCOGEN solver of the subproblem's pattern
                (the sources `scvx/backends/qoco_custom.py` generated and cached), the SCP loop and `main`
                (`c/`), a CMakeLists.txt;
* `build.py`    cmake and make, one job, each failure one line;
* `check.py`    the program run, its JSON read and compared with the same variant solved in Python from
                the same guess, its controls replayed by the shared open-loop check (eps_OL);
* `table.py`    the timing table of results/export/;
* `command.py`  the subcommand.

What is exported and why: docs/export.md.
"""
