"""The openpi wire format (msgpack + numpy) and the observation keys `atomvla serve` accepts."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from atomvla_core.serve.protocol import RequestError, observation_from_request, pack, unpack

DTYPES = st.sampled_from(["uint8", "int32", "int64", "float32", "float64", "bool"])


@given(hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=4, max_side=5)))
def test_arrays_round_trip_with_dtype_and_shape(a):
    b = unpack(pack({"x": a}))["x"]
    assert b.dtype == a.dtype and b.shape == a.shape
    np.testing.assert_array_equal(b, a)


def test_the_layout_is_openpis_maps_with_byte_keys():
    """openpi_client.msgpack_numpy reads {b"__ndarray__", b"data", b"dtype", b"shape"}: the raw map."""
    raw = msgpack.unpackb(pack({"a": np.arange(3, dtype=np.int16), "s": np.float32(1.5)}))
    assert raw["a"] == {
        b"__ndarray__": True,
        b"data": np.arange(3, dtype=np.int16).tobytes(),
        b"dtype": "<i2",
        b"shape": [3],
    }
    assert raw["s"] == {b"__npgeneric__": True, b"data": 1.5, b"dtype": "<f4"}
    assert type(unpack(pack(np.float32(1.5)))) is np.float32


def test_object_arrays_are_refused():
    with pytest.raises(TypeError, match="cannot be sent"):
        pack({"x": np.array([None, 1], dtype=object)})


IMG = np.zeros((24, 32, 3), np.uint8)


def test_openpi_libero_keys_map_onto_the_policys_cameras():
    req = {
        "observation/image": IMG,
        "observation/wrist_image": IMG + 1,
        "observation/state": np.zeros(8),
        "prompt": "x",
    }
    obs = observation_from_request(req, ("head", "wrist_right"), 8)
    assert set(obs.images) == {"head", "wrist_right"} and obs.images["wrist_right"][0, 0, 0] == 1
    assert obs.instruction == "x" and obs.subtask == "" and obs.seed is None


def test_r1_lite_keys_with_subtask_and_seed():
    req = {"observation/images/head": IMG.transpose(2, 0, 1), "observation/state": list(range(14))}
    req |= {"prompt": " put it in ", "subtask": "Pick up the red cube", "seed": np.int64(3)}
    obs = observation_from_request(req, ("head",), 14)
    assert obs.images["head"].shape == (24, 32, 3)  # C x H x W accepted
    assert obs.state.tolist() == list(range(14)) and obs.instruction == "put it in" and obs.seed == 3


@pytest.mark.parametrize(
    "change, message",
    [
        ({"observation/state": np.zeros(8)}, "takes 14 values, got 8"),
        ({"observation/state": [0.0] * 13 + [float("nan")]}, "NaN or inf at \\[13\\]"),
        ({"observation/state": "abc"}, "not numbers"),
        ({"observation/images/head": IMG.astype(np.float32)}, "expected uint8"),
        ({"observation/images/head": IMG[..., 0]}, "H x W x 3"),
        ({"observation/images/wrist": IMG}, "unknown cameras \\['wrist'\\]"),
        ({"observation/image": IMG}, "not both"),
        ({"prompt": ""}, "missing 'prompt'"),
        ({"seed": "x"}, "seed: expected an integer"),
        ({"subtask": 3}, "subtask: expected text"),
        ({"num_steps": -2}, "num_steps: -2 out of 1..1000"),
        ({"num_steps": np.zeros(3)}, "num_steps: expected an integer"),
    ],
)
def test_malformed_requests_say_what_is_wrong(change, message):
    req = {"observation/images/head": IMG, "observation/state": np.zeros(14), "prompt": "put"} | change
    with pytest.raises(RequestError, match=message):
        observation_from_request(req, ("head",), 14)


def test_missing_pieces():
    with pytest.raises(RequestError, match="missing images for cameras \\['head'\\]"):
        observation_from_request({"observation/state": np.zeros(14), "prompt": "p"}, ("head",), 14)
    with pytest.raises(RequestError, match="missing 'observation/state'"):
        observation_from_request({"observation/images/head": IMG, "prompt": "p"}, ("head",), 14)
    with pytest.raises(RequestError, match="expected a dict"):
        observation_from_request([1, 2], ("head",), 14)
