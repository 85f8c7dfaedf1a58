"""numba's compile flags hashed and compared without rebuilding their dicts (safefilter._numba.flags).

The golden ticks (tests/cruise, bit for bit) check the package's own code; these check that the
patched ``TargetConfig`` gives numba's own answers, and that overloads compiled under different
flags are still told apart.
"""

import itertools

import pytest
from numba import njit
from numba.core import targetconfig
from numba.core.compiler import Flags
from numba.extending import overload

from safefilter._numba import flags


def _reference_values(config):
    # numba's own values(): every option through its property
    return {name: getattr(config, name) for name in config.options}


def _configs():
    plain = Flags()
    fastmath = Flags()
    fastmath.fastmath = True
    default_set = Flags()  # an option set to its default equals one left unset
    default_set.nrt = Flags.options["nrt"].default
    two = Flags()
    two.error_model = "numpy"
    two.no_cpython_wrapper = True
    other_error = Flags()
    other_error.error_model = "python"
    copied = Flags(copy_from=two)
    return [plain, fastmath, default_set, two, other_error, copied]


def test_the_patch_is_installed_on_this_numba():
    # if numba's TargetConfig changes, the patch stands down: compiling gets ~20 % slower
    assert flags.faster_flag_keys()
    assert targetconfig.TargetConfig.values is flags._values


@pytest.mark.parametrize("index", range(6))
def test_values_and_hash_are_numba_s_own(index):
    config = _configs()[index]
    assert config.values() == _reference_values(config)
    assert hash(config) == hash(tuple(sorted(_reference_values(config))))


def test_equality_is_numba_s_own_for_every_pair():
    configs = _configs()
    for a, b in itertools.product(configs, configs):
        assert (a == b) == (_reference_values(a) == _reference_values(b)), (a, b)
    assert configs[0] == configs[2]  # an explicit default
    assert configs[3] == configs[5]  # a copy
    assert configs[3] != configs[4]
    assert configs[0].__eq__(object()) is NotImplemented


def _reciprocal(x):
    pass


@overload(_reciprocal)
def _reciprocal_overload(x):
    def implementation(x):
        return 1.0 / x
    return implementation


@njit(error_model="numpy")
def _reciprocal_numpy(x):
    return _reciprocal(x)


@njit(error_model="python")
def _reciprocal_python(x):
    return _reciprocal(x)


def test_an_overload_under_other_flags_is_compiled_again():
    # numba caches an overload's implementation per flags: conflating the two error models
    # would hand the second caller the first's division, which does not raise
    assert _reciprocal_numpy(0.0) == float("inf")
    with pytest.raises(ZeroDivisionError):
        _reciprocal_python(0.0)
