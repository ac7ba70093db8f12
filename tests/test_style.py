"""One display name and one colour per scheme, the paper's short names, in one place."""
from ocp import methods as M

from compare import style


def test_every_scheme_has_one_name_and_one_colour():
    assert not style.missing()
    names = [style.name(m) for m in M.ALL_IDS]
    colours = [style.color(m) for m in M.ALL_IDS]
    assert len(set(names)) == len(names) and len(set(colours)) == len(colours)


def test_the_names_are_the_papers():
    assert style.name("dopri5") == "RK5" and style.name("gl2") == "GL2" and style.name("lobatto3a") == "Lobatto IIIA"
    assert style.name("not-a-scheme") == "not-a-scheme"
