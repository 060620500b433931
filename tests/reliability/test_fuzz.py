"""Bounded-time fuzzing (hypothesis, few examples, no deadline) of the MCAP reader and the code validator."""

from __future__ import annotations

import ast

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.reliability import mcap_cases as mc
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError
from vlmimic_pipeline.skills.sandbox import SandboxError, check_source

FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
REF = mc.REFERENCE


def read(tmp_path, data: bytes) -> str:
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(data)
    try:
        DemoVideo(path)
    except VideoFormatError as error:        # the only acceptable failure, naming the file
        assert error.path == str(path) and error.reason
        return "refused"
    return "accepted"


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, len(REF) - 1), st.integers(1, 255)), min_size=1, max_size=4,
                     unique_by=lambda flip: flip[0]))
def test_every_byte_corruption_of_a_valid_video_is_detected(tmp_path, flips, record_case):
    data = bytearray(REF)
    for offset, mask in flips:
        data[offset] ^= mask
    # every byte is under a CRC, a magic or a structural check, so no corruption goes unnoticed
    assert read(tmp_path, bytes(data)) == "refused"
    record_case("fuzzing", "hypothesis, 60 examples: 1-4 random bytes of a valid video corrupted",
                "every example refused with a VideoFormatError naming the file (none accepted, no other exception)")


@FUZZ
@given(cut=st.integers(0, len(REF) - 1), junk=st.binary(max_size=64))
def test_truncated_or_extended_videos_are_refused(tmp_path, cut, junk, record_case):
    assert read(tmp_path, REF[:cut] + junk) == "refused"
    record_case("fuzzing", "hypothesis, 60 examples: a valid video cut anywhere, up to 64 junk bytes appended",
                "every example refused with a VideoFormatError")


@FUZZ
@given(payload=st.binary(max_size=512))
def test_arbitrary_bytes_after_the_magic_never_crash_the_reader(tmp_path, payload, record_case):
    assert read(tmp_path, mc.MCAP_MAGIC + payload + mc.MCAP_MAGIC) == "refused"
    record_case("fuzzing", "hypothesis, 60 examples: arbitrary bytes (<= 512) between the two MCAP magics",
                "every example refused with a VideoFormatError; no other exception, no hang")


SAFE_PROGRAM = ("import numpy as np\n\ndef estimate_parameters(props):\n    return {}\n\n"
                "def generate_trajectory(params, props):\n    return [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]\n")
NAMES = st.sampled_from(["os", "sys", "open", "eval", "exec", "__import__", "getattr", "np", "math", "x",
                         "subprocess", "__builtins__", "globals", "compile", "type", "object"])
ATTRS = st.sampled_from(["system", "__class__", "__subclasses__", "__globals__", "f_back", "load", "save",
                         "tofile", "sum", "sqrt", "linalg", "ctypes", "mro", "gi_frame"])


@st.composite
def hostile_line(draw) -> str:
    name, attr = draw(NAMES), draw(ATTRS)
    forms = [f"import {name}", f"from {name} import {attr}", f"{name}.{attr}()", f"{name}('x')",
             f"y = {name}.{attr}", f"y = ().{attr}", f"y = [c for c in {name}.{attr}]", f"lambda: {name}.{attr}"]
    return draw(st.sampled_from(forms))


@FUZZ
@given(lines=st.lists(hostile_line(), min_size=1, max_size=3), where=st.sampled_from(["top", "body"]))
def test_the_trajectory_code_validator_refuses_hostile_additions(lines, where, record_case):
    if where == "top":
        source = "\n".join(lines) + "\n" + SAFE_PROGRAM
    else:
        source = SAFE_PROGRAM.replace("    return [[", "\n".join("    " + line for line in lines) + "\n    return [[")
    dangerous = any(token in source for token in ("os", "sys", "open", "eval", "exec", "__", "getattr",
                                                  "subprocess", "globals", "compile", "type(", "object",
                                                  "f_back", "load", "save", "tofile", "ctypes", "mro", "gi_frame"))
    try:
        check_source(source)
    except SandboxError as error:
        assert error.reason in ("refused", "syntax_error", "missing_function")
    else:
        ast.parse(source)
        assert not dangerous, f"accepted: {source!r}"
    record_case("fuzzing", "hypothesis, 60 examples: a valid trajectory program with 1-3 hostile lines (imports, "
                           "dunder/frame attributes, builtins, numpy file I/O) for skills.sandbox.check_source",
                "every program holding a dangerous name was refused")


@FUZZ
@given(text=st.text(max_size=300))
def test_the_validator_answers_any_text_with_none_or_a_sandbox_error(text, record_case):
    try:
        check_source(text)
    except SandboxError as error:
        assert error.reason in ("refused", "syntax_error", "missing_function")
    record_case("fuzzing", "hypothesis, 60 examples: arbitrary text for skills.sandbox.check_source",
                "answered by None or a SandboxError only (no other exception)")


def _folder(root, k_text: str, color_sizes, depth_sizes, depth_scale: int, names) -> "Path":
    import cv2
    import numpy as np

    for sub in ("rgb", "depth"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    (root / "cam_K.txt").write_text(k_text)
    for name, (ch, cw), (dh, dw) in zip(names, color_sizes, depth_sizes):
        cv2.imwrite(str(root / "rgb" / f"{name}.png"), np.full((ch, cw, 3), 120, np.uint8))
        cv2.imwrite(str(root / "depth" / f"{name}.png"), np.full((dh, dw), depth_scale, np.uint16))
    return root


SIZES = st.sampled_from([(8, 8), (8, 12), (12, 8)])
K_TEXTS = st.one_of(st.just("100 0 6 0 100 4 0 0 1"), st.text(max_size=40),
                    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=10).map(
                        lambda v: " ".join(map(str, v))))


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(k_text=K_TEXTS, color=st.lists(SIZES, min_size=1, max_size=3), depth=st.lists(SIZES, min_size=0, max_size=3),
       depth_scale=st.sampled_from([0, 1, 800, 65535]),
       names=st.lists(st.sampled_from(["0", "1", "2", "000010", "x"]), min_size=1, max_size=3, unique=True))
def test_the_folder_converter_accepts_or_refuses_with_one_clear_error(tmp_path_factory, k_text, color, depth,
                                                                       depth_scale, names, record_case):
    from vlmimic_pipeline.io.folder_video import convert_folder

    root = _folder(tmp_path_factory.mktemp("folder"), k_text, color, depth, depth_scale, names)
    out = root.with_name(root.name + "_out.mcap")
    try:
        convert_folder(root, out)
    except VideoFormatError as error:        # FolderFormatError subclasses it: the one acceptable failure
        assert str(root) in str(error) and error.reason
        assert not out.exists()
    else:
        assert DemoVideo(out).info.frames >= 1
    record_case("fuzzing", "hypothesis, 40 examples: BundleSDF-style folders with random cam_K.txt text, "
                "mismatched colour/depth sizes and counts, zero or absurd depth, odd frame names",
                "each either converted to a readable demo or refused with one VideoFormatError naming the folder")
