"""Sizes, the contract of an answer and the numerical tolerances shared by every
path of the projection core (the careful solver of :mod:`safefilter.core.kernels`,
the lean pass of :mod:`safefilter.core.fast_path`, the one-input pass of
:mod:`safefilter.core.interval`): one home, so the paths cannot drift apart."""

N_MAX = 16
M_MAX = 64

# The contract of an OPTIMAL answer: no row violated by more than this,
# relative to max(1, |h_i|, ||G_i|| ||u||); bounds hold exactly.
CONTRACT = 1e-12
_HALF_CONTRACT = 0.5 * CONTRACT

_EPS = 2.220446049250313e-16
# A row counts as violated when its residual exceeds this many ulps of the
# numbers y was computed from (see _gi_solve): below that its sign is noise.
_VIOLATION_ULPS = 8.0
# The final check of every row (active ones included) at the answer.
_VERIFY_ULPS = 64.0
# A new (unit) normal whose component orthogonal to the active normals is
# below this is treated as linearly dependent on them.
_DEPENDENCE_TOL = 1e-12
# A multiplier direction r_j counts as positive only above this size (unit rows).
_RATIO_TOL = 1e-13

# Rows whose coefficients are all this small count as zero rows: dividing by
# their norm would overflow, and no finite input moves them.
_TINY_ROW = 1e-290
