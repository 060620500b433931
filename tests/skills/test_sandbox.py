"""The trajectory-code sandbox: legitimate programs run, hostile ones are stopped, and each process
layer holds with the AST check bypassed."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from tests.skills.hostile_programs import HOSTILE_PROGRAMS, Hostile, escaping, program
from vlmimic_pipeline.skills import sandbox
from vlmimic_pipeline.skills.sandbox import SandboxError, check_source, run_trajectory_code, validate_trajectory

PROPS = {
    "slave": {"pose_in_master": [0.12, -0.04, 0.30, 0.0, 0.0, 0.0, 1.0], "extents": [0.05, 0.05, 0.08]},
    "master": {"pose_in_master": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "extents": [0.20, 0.20, 0.10]},
}

PLACE_ON_TOP = '''
import numpy as np
import math

def estimate_parameters(props):
    start = np.array(props["slave"]["pose_in_master"][:3])
    lift = 0.10 * max(1.0, props["slave"]["extents"][2] / 0.05)
    return {"start": start.tolist(), "lift": lift, "goal": [0.0, 0.0, props["master"]["extents"][2] / 2 + props["slave"]["extents"][2] / 2]}

def generate_trajectory(params, props):
    q = props["slave"]["pose_in_master"][3:]
    s = np.array(params["start"]); g = np.array(params["goal"])
    poses = []
    for t in np.linspace(0, 1, 10):
        p = s + (g - s) * t
        p[2] += params["lift"] * math.sin(math.pi * t)
        poses.append([*p.tolist(), *q])
    return poses
'''

# Returns an (N, 7) array, uses helpers, comprehensions, `from math import`, annotations, print.
INSERT_ALONG_AXIS = '''
import numpy as np
from math import cos, sin, pi


def yaw_quaternion(yaw: float) -> list:
    return [0.0, 0.0, sin(yaw / 2), cos(yaw / 2)]


def estimate_parameters(props: dict) -> dict:
    depth = props["master"]["extents"][2]
    return {"depth": depth, "steps": 5, "yaw": pi / 2}


def generate_trajectory(params: dict, props: dict) -> np.ndarray:
    print("debugging output goes nowhere")
    heights = np.linspace(params["depth"], 0.0, params["steps"])
    rows = [[0.0, 0.0, float(h), *yaw_quaternion(params["yaw"])] for h in heights]
    return np.array(rows)
'''

# Quaternion given with norm 2: the sandbox normalises it.
UNNORMALISED_QUATERNION = '''
import numpy as np

def estimate_parameters(props):
    return {"scale": 2.0}

def generate_trajectory(params, props):
    return [[0.1, 0.0, 0.2, 0.0, 0.0, 0.0, params["scale"]], [0.1, 0.0, 0.3, 0.0, params["scale"], 0.0, 0.0]]
'''

# numpy functions that import their helpers lazily from C (through the program's builtins).
NUMPY_BREADTH = '''
import numpy as np

def estimate_parameters(props):
    a = np.linspace(0.0, 1.0, 11)
    m = np.eye(3) + 0.1 * np.ones((3, 3))
    values = [np.std(a), np.var(a), np.median(a), np.percentile(a, 30), np.linalg.det(m),
              np.linalg.svd(m)[1].sum(), np.polyfit(a, a ** 2, 2).sum(), np.unique(np.round(a, 1)).size,
              np.histogram(a, bins=3)[0].sum(), np.einsum("ij,ij->", m, m), np.interp(0.5, a, a ** 2)]
    return {"values": [float(v) for v in values]}

def generate_trajectory(params, props):
    return [[v / 100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] for v in params["values"]]
'''


def reference_run(source: str, props: dict) -> list[list[float]]:
    """The same program run in this process with full Python: for our own, trusted fixtures only."""
    namespace: dict = {}
    exec(compile(source, "<reference>", "exec"), namespace)
    poses = np.asarray(namespace["generate_trajectory"](namespace["estimate_parameters"](props), props), float)
    poses[:, 3:] /= np.linalg.norm(poses[:, 3:], axis=1, keepdims=True)
    return poses.tolist()


SECCOMP_AVAILABLE = sandbox._worker_environment()[2]
IS_ROOT = os.geteuid() == 0
requires_seccomp = pytest.mark.skipif(not SECCOMP_AVAILABLE, reason="pyseccomp/libseccomp not available")
requires_root = pytest.mark.skipif(not IS_ROOT, reason="network namespace and uid drop need root")
RLIMITS_ONLY = {"isolate": False, "seccomp": False}


def seccomp_only(*extra):
    return pytest.param({"isolate": False, "seccomp": True}, *extra, id="seccomp-only", marks=requires_seccomp)


def isolation_only(*extra):
    return pytest.param({"isolate": True, "seccomp": False}, *extra, id="netns-and-nobody-only", marks=requires_root)


SECCOMP_ONLY, ISOLATION_ONLY = seccomp_only(), isolation_only()


# --- legitimate programs -------------------------------------------------------------------------

@pytest.mark.parametrize("source", [PLACE_ON_TOP, INSERT_ALONG_AXIS, UNNORMALISED_QUATERNION, NUMPY_BREADTH],
                         ids=["place_on_top", "insert_along_axis", "unnormalised_quaternion", "numpy_breadth"])
def test_legitimate_program_returns_its_poses(source):
    poses = run_trajectory_code(source, PROPS)
    np.testing.assert_allclose(poses, reference_run(source, PROPS), atol=1e-12)


def test_place_on_top_starts_at_slave_and_ends_on_master():
    poses = np.array(run_trajectory_code(PLACE_ON_TOP, PROPS))
    assert poses.shape == (10, 7)
    np.testing.assert_allclose(poses[0, :3], PROPS["slave"]["pose_in_master"][:3])
    np.testing.assert_allclose(poses[-1, :3], [0.0, 0.0, 0.09], atol=1e-12)  # 0.10/2 + 0.08/2
    assert poses[5, 2] > poses[0, 2]  # lifted on the way


def test_props_with_numpy_values_are_accepted():
    props = {**PROPS, "slave": {**PROPS["slave"], "pose_in_master": np.array(PROPS["slave"]["pose_in_master"])}}
    assert run_trajectory_code(PLACE_ON_TOP, props) == run_trajectory_code(PLACE_ON_TOP, PROPS)


@pytest.mark.parametrize("source", [PLACE_ON_TOP, INSERT_ALONG_AXIS, NUMPY_BREADTH])
def test_check_source_accepts_legitimate_programs(source):
    assert check_source(source) is None


@pytest.mark.parametrize("name", sorted(sandbox.NUMPY_NAMES))
def test_allowed_numpy_names_exist(name):
    assert hasattr(np, name)


@pytest.mark.parametrize("name", sorted(sandbox.NUMPY_SUBMODULES["linalg"]))
def test_allowed_linalg_names_exist(name):
    assert hasattr(np.linalg, name)


def test_parent_and_worker_agree_on_builtins():
    from vlmimic_pipeline.skills import _sandbox_worker

    assert sandbox.SAFE_BUILTIN_NAMES == set(_sandbox_worker.SAFE_BUILTIN_NAMES) | {"print"}


def test_isolation_report_names_the_layers_in_force():
    facts = sandbox.isolation_report()
    assert facts["ready"] is True
    assert facts["seccomp"] is SECCOMP_AVAILABLE
    if IS_ROOT:
        assert facts["uid"] == 65534 and facts["netns"] is True


# --- the hostile corpus --------------------------------------------------------------------------

@pytest.mark.parametrize("hostile", HOSTILE_PROGRAMS, ids=[h.name for h in HOSTILE_PROGRAMS])
def test_hostile_program_is_stopped(hostile: Hostile, tmp_path):
    marker = tmp_path / "marker"
    source = hostile.source.replace("MARKER", str(marker))
    # a short clock for the programs that are stopped by it; the others get room on a loaded machine,
    # so what stops them is what the test is about, not the load
    timeout_s = 1.0 if "timeout" in hostile.reasons else 10.0
    with pytest.raises(SandboxError) as info:
        run_trajectory_code(source, PROPS, timeout_s=timeout_s)
    assert info.value.reason in hostile.reasons, str(info.value)
    assert isinstance(info.value, ValueError)
    assert not marker.exists()


def test_corpus_is_large_and_names_are_unique():
    names = [h.name for h in HOSTILE_PROGRAMS]
    assert len(names) >= 25 and len(set(names)) == len(names)


def test_refusal_says_what_was_refused():
    with pytest.raises(SandboxError, match=r"'import os'.*line 1"):
        check_source(program("pass", "import os"))


# --- the process layers alone (AST check bypassed) -----------------------------------------------

def run_unchecked(body: str, *, timeout_s: float = 5.0, cpu_limit_s: float = 2.0, **layers):
    return sandbox._run_in_worker(escaping(body), PROPS, timeout_s=timeout_s, cpu_limit_s=cpu_limit_s, **layers)


@pytest.fixture
def shared_dir():
    """A directory anyone may write to, so only the sandbox stands between program and disk."""
    path = Path(tempfile.mkdtemp(prefix="sandbox-shared-", dir="/tmp"))
    path.chmod(0o777)
    yield path
    for child in path.iterdir():
        child.unlink()
    path.rmdir()


def test_escape_prelude_really_escapes_restricted_builtins():
    # Without this the other unchecked tests would prove nothing.
    poses = run_unchecked("return [[len(B), 0, 0, 0, 0, 0, 1]]", **RLIMITS_ONLY)
    assert poses[0][0] > 100  # the real builtins, not the restricted set


@pytest.mark.parametrize("layers, mode", [seccomp_only(0o777), isolation_only(0o755)])
def test_unchecked_file_creation_is_blocked(layers, mode, shared_dir):
    shared_dir.chmod(mode)
    marker = shared_dir / "marker"
    with pytest.raises(SandboxError) as info:
        run_unchecked(f"fd = os.open({str(marker)!r}, os.O_WRONLY | os.O_CREAT, 0o666)\nos.write(fd, b'x')", **layers)
    assert info.value.reason == "exception" and "PermissionError" in str(info.value)
    assert not marker.exists()


def test_unchecked_write_to_existing_file_is_blocked_by_fsize(shared_dir):
    victim = shared_dir / "victim"
    victim.write_bytes(b"original")
    victim.chmod(0o666)
    with pytest.raises(SandboxError) as info:
        run_unchecked(f"fd = os.open({str(victim)!r}, os.O_WRONLY)\nos.write(fd, b'tampered')", **RLIMITS_ONLY)
    assert info.value.reason in {"exception", "crashed"}
    assert victim.read_bytes() == b"original"


@requires_seccomp
def test_unchecked_exec_is_blocked(shared_dir):
    marker = shared_dir / "marker"
    with pytest.raises(SandboxError, match="PermissionError"):
        run_unchecked(f"os.execv('/bin/sh', ['sh', '-c', 'touch {marker}'])", isolate=False)
    assert not marker.exists()


@pytest.mark.parametrize("layers", [SECCOMP_ONLY, ISOLATION_ONLY])
def test_unchecked_fork_is_blocked(layers):
    with pytest.raises(SandboxError) as info:
        run_unchecked("pid = os.fork()\nif pid == 0:\n    os._exit(0)", **layers)
    assert info.value.reason == "exception"
    assert "PermissionError" in str(info.value) or "BlockingIOError" in str(info.value)


@pytest.mark.parametrize("layers", [SECCOMP_ONLY, ISOLATION_ONLY])
def test_unchecked_network_is_blocked(layers):
    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = listener.getsockname()[1]
        body = (
            "ctypes = real_import('ctypes')\n"
            "libc = ctypes.CDLL(None, use_errno=True)\n"
            "fd = libc.socket(2, 1, 0)\n"
            "rc = -1\n"
            "if fd >= 0:\n"
            f"    rc = libc.connect(fd, B['bytes']([2, 0, {port >> 8}, {port & 255}, 127, 0, 0, 1] + [0] * 8), 16)\n"
            "return [[fd, rc, 0, 0, 0, 0, 1]]"
        )
        poses = run_unchecked(body, **layers)
        listener.settimeout(0.2)
        with pytest.raises(TimeoutError):
            listener.accept()
    assert poses[0][1] == -1  # connect failed (or socket() itself did)


@pytest.mark.parametrize("layers", [SECCOMP_ONLY, ISOLATION_ONLY])
def test_unchecked_signals_to_other_processes_are_blocked(layers):
    bystander = subprocess.Popen(["sleep", "30"])
    try:
        with pytest.raises(SandboxError, match="PermissionError"):
            run_unchecked(f"os.kill({bystander.pid}, 9)", **layers)
        time.sleep(0.05)
        assert bystander.poll() is None
    finally:
        bystander.kill()
        bystander.wait()


@pytest.mark.parametrize("layers", [SECCOMP_ONLY, ISOLATION_ONLY])
def test_unchecked_limits_cannot_be_lifted(layers):
    with pytest.raises(SandboxError) as info:
        run_unchecked("r = real_import('resource')\nr.setrlimit(r.RLIMIT_CPU, (r.RLIM_INFINITY, r.RLIM_INFINITY))", **layers)
    assert info.value.reason == "exception"


def test_unchecked_cpu_burn_is_stopped_by_rlimit_cpu():
    started = time.monotonic()
    with pytest.raises(SandboxError) as info:
        run_unchecked("while True:\n    pass", timeout_s=30.0, cpu_limit_s=1.0, **RLIMITS_ONLY)
    assert info.value.reason == "cpu_limit"
    assert time.monotonic() - started < 15.0  # far below the 30 s wall clock


def test_unchecked_sleep_is_stopped_by_wall_clock():
    started = time.monotonic()
    with pytest.raises(SandboxError) as info:
        run_unchecked("real_import('time').sleep(60)", timeout_s=0.5, cpu_limit_s=5.0, **RLIMITS_ONLY)
    assert info.value.reason == "timeout"
    assert time.monotonic() - started < 15.0


def test_unchecked_allocation_is_stopped_by_rlimit_as():
    with pytest.raises(SandboxError) as info:
        run_unchecked("buffer = B['bytearray'](2 * 10**9)", **RLIMITS_ONLY)
    assert info.value.reason == "memory_limit"


def test_unchecked_output_flood_is_capped():
    with pytest.raises(SandboxError) as info:
        run_unchecked("os.write(1, b'x' * (8 << 20))", **RLIMITS_ONLY)
    assert info.value.reason == "malformed_output"


def test_worker_does_not_inherit_the_environment(monkeypatch):
    monkeypatch.setenv("VLMIMIC_SANDBOX_SECRET", "hunter2")
    poses = run_unchecked("return [[1.0 if 'VLMIMIC_SANDBOX_SECRET' in os.environ else 0.0, 0, 0, 0, 0, 0, 1]]",
                          **RLIMITS_ONLY)
    assert poses[0][0] == 0.0


# --- output validation ---------------------------------------------------------------------------

@pytest.mark.parametrize("poses", [
    [], "poses", [[0, 0, 0, 0, 0, 0]], [[0, 0, 0, 0, 0, 0, 1, 0]], [[math.nan, 0, 0, 0, 0, 0, 1]],
    [[0, 0, 0, 0, 0, 0, math.inf]], [[11.0, 0, 0, 0, 0, 0, 1]], [[0, 0, 0, 0, 0, 0, 0.4]],
    [[0, 0, 0, 0, 0, 0, 2.1]], [[0, 0, 0, "0", 0, 0, 1]], [[0, 0, 0, 0, 0, 0, True]],
    [[0, 0, 0, 0, 0, 0, 1]] * 2001, [(0, 0, 0, 0, 0, 0, 1)],
], ids=["empty", "string", "six", "eight", "nan", "inf", "far", "short_quat", "long_quat", "str_value",
        "bool_value", "too_many", "tuple_pose"])
def test_validate_trajectory_rejects(poses):
    with pytest.raises(SandboxError) as info:
        validate_trajectory(poses)
    assert info.value.reason == "malformed_output"


@pytest.mark.parametrize("quaternion, expected", [
    ([0, 0, 0, 1], [0, 0, 0, 1]), ([0, 0, 0, 1.0005], [0, 0, 0, 1]), ([0, 0, 0.6, 0.6], [0, 0, 0.5 ** 0.5, 0.5 ** 0.5]),
])
def test_validate_trajectory_normalises_quaternions(quaternion, expected):
    (pose,) = validate_trajectory([[1, 2, 3, *quaternion]])
    np.testing.assert_allclose(pose, [1, 2, 3, *expected], atol=1e-12)
