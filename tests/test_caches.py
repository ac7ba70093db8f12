"""Every family caches what it builds on the transcription, weakly: once a transcription is dropped, its
solver objects go with it (a closed-loop campaign builds a transcription per re-plan; a strong reference
back from a cached object to its key kept every one alive, about 0.2 GB a re-plan)."""
import dataclasses
import gc
import weakref

import pytest

from compare import solvers
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription


@pytest.mark.parametrize("name", ["ipopt", "fatrop", "scvx"])
def test_a_dropped_transcription_is_freed(name):
    p = dataclasses.replace(load_problem(), nodes=5)
    t = Transcription(p, "gl2", objective="min-fuel")
    s = solvers.get(name)
    assert s.solve(t, straight_line_guess(p, 5.0, lateral_thrust=0.1), s.load_options()).success
    ref = weakref.ref(t)
    del t
    gc.collect()
    assert ref() is None
