"""tests/compile_ahead.py names real families and splits them without loss."""

from tests.compile_ahead import FAMILIES, codes, shares

from safefilter.cruise import family


def test_every_listed_family_name_is_the_family_it_builds():
    for name in FAMILIES:
        assert family.get(*codes(name)).name == name  # built, not compiled


def test_the_shares_hold_every_family_once_and_the_predictive_ones_together():
    for n in (2, 3):
        split = shares(n)
        assert sorted(name for share in split for name in share) == sorted(FAMILIES)
        assert {name for name in FAMILIES if "predictive" in name} <= set(split[0])
