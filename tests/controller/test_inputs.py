"""The controller's inputs (`controller.inputs`): plain floats for the 500 Hz path."""

from __future__ import annotations

import numpy as np

from controller.inputs import ControllerInput, ReleaseDetector, floats


def test_floats_are_python_floats_of_the_same_values():
    x = np.array([0.1, -2.5, 3.0])
    assert floats(x) == [0.1, -2.5, 3.0] and all(type(v) is float for v in floats(x))
    f32 = np.array([0.1, 0.2], dtype=np.float32)
    assert floats(f32) == [float(np.float32(0.1)), float(np.float32(0.2))]
    assert floats([1, 2, 3]) == [1.0, 2.0, 3.0] and type(floats([1])[0]) is float
    assert floats(np.arange(4.0).reshape(2, 2)) == [0.0, 1.0, 2.0, 3.0]
    assert floats((0.5, 0.25)) == [0.5, 0.25]


def test_an_input_defaults_to_a_request_with_the_body_untracked():
    inp = ControllerInput(0.0, np.zeros(6), np.zeros(6), np.zeros(6), 0.0, None, 0.0)
    assert inp.request and inp.body_m is None and inp.earlier_wrenches == ()


def test_any_object_with_the_streaming_api_is_a_detector():
    class Scripted:
        probability = 0.0

        def reset(self) -> None: ...

        def push(self, wrench: np.ndarray) -> bool:
            return False

    assert isinstance(Scripted(), ReleaseDetector)
    assert not isinstance(object(), ReleaseDetector)
