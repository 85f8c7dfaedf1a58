"""tests/compile_ahead.py names real families and splits them without loss."""

from tests.compile_ahead import FAMILIES, codes, order

from safefilter.cruise import family


def test_every_listed_family_name_is_the_family_it_builds():
    for name in FAMILIES:
        assert family.get(*codes(name)).name == name  # built, not compiled


def test_the_order_holds_every_family_once_and_one_predictive_family_first():
    names = order()
    assert sorted(names) == sorted(FAMILIES)
    predictive = [i for i, name in enumerate(names) if "predictive" in name]
    # one compiles the horizon QP while the others compile what does not link it
    assert predictive[0] == 0 and predictive[1:] == list(range(len(names) - len(predictive) + 1, len(names)))
