"""The pieces' codec and runner (:mod:`pidpole_core.pieces`), and ``certify`` as steps: the
document is the same for every split of its ranking (issue 27: shard invariance)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pidpole_core import test_bench
from pidpole_core.certify import PIECES, Region, certify_steps
from pidpole_core.pieces import decode, encode, run_steps


@given(st.lists(st.floats(allow_nan=False), max_size=20))
def test_the_codec_keeps_every_float_exactly_infinities_included(values):
    back = decode(encode({"x": np.array(values, dtype=float), "t": tuple(values)}))
    assert back["x"] == values and back["t"] == values
    assert all(type(v) is float for v in back["x"])


@given(
    st.lists(st.floats(), max_size=12),
    st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128]),
    st.booleans(),
)
def test_an_array_converts_as_its_items_one_by_one(values, dtype, keep):
    # the reference: the array's items converted one at a time (the path before the whole
    # array's shortcut); a 2-D array too
    from pidpole_core.serialize import jsonable

    with np.errstate(all="ignore"):
        a = np.array([v if np.isfinite(v) or dtype in (np.float64, np.float32, np.complex128)
                      else 0.0 for v in values]).astype(dtype)  # fmt: skip
    want = [jsonable(x, keep_nonfinite=keep) for x in a]
    got = jsonable(a, keep_nonfinite=keep)
    assert str(got) == str(want)  # NaN compares by its text
    assert str(jsonable(np.vstack([a, a]), keep_nonfinite=keep)) == str([want, want])


def test_the_codec_writes_nan_and_numpy_scalars():
    back = decode(encode([np.float64(math.nan), np.int64(3), np.bool_(True), None]))
    assert math.isnan(back[0]) and back[1:] == [3, True, None]


def test_a_batch_is_sent_its_results_in_order():
    def steps():
        first = yield [("neg", {"x": 1.5}), ("neg", {"x": -2})]
        second = yield []
        third = yield [("neg", {"x": v}) for v in first]
        return first, second, third

    assert run_steps(steps(), {"neg": lambda x: -x}) == ([-1.5, 2], [], [1.5, -2])


def test_the_certificate_is_the_same_for_every_split_of_the_ranking():
    g = test_bench()["G3"]
    region = Region.around(g, 0.1, L=0.2)

    def doc(chunks):
        d = run_steps(certify_steps(g, region, samples=2000, max_ms=1.8, chunks=chunks), PIECES)
        d.pop("timing")
        return d

    one = doc(1)
    assert one["candidates"]["n"] > 7
    assert doc(7) == one and doc(1000) == one  # more pieces than candidates: one each
