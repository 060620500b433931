"""Runs untrusted trajectory code (DESIGN.md §6): AST allow-list, then an isolated worker process.

A program defines ``estimate_parameters(props) -> dict`` and
``generate_trajectory(params, props) -> [[x, y, z, qx, qy, qz, qw], ...]`` (slave poses in the
master frame) and may import only ``numpy as np`` and ``math``. Layers, each meant to hold alone:

1. ``check_source``: an allow-list over the syntax tree (node types, names, attributes, numpy
   functions); refused code never runs.
2. ``_run_in_worker``: ``python -I -S -B`` in a new session with a minimal environment; inside, a
   private network namespace and uid nobody (when started as root), rlimits (CPU, address space,
   no file writes, few descriptors, no processes), a seccomp filter (when pyseccomp is
   importable) and restricted builtins; the parent kills the process group at the wall-clock
   deadline and caps what it reads back.
3. ``validate_trajectory``: the result must be well-formed, finite and bounded.
"""

from __future__ import annotations

import ast
import ctypes.util
import importlib.util
import json
import math
import os
import selectors
import signal
import subprocess
import sys
import time
from functools import lru_cache
from pathlib import Path
from typing import Any

WORKER_PATH = Path(__file__).with_name("_sandbox_worker.py")
MAX_SOURCE_CHARS = 64_000
MAX_POSES = 2000
MAX_POSITION_M = 10.0
QUATERNION_NORM_RANGE = (0.5, 2.0)
MEMORY_LIMIT_BYTES = 1 << 30
STARTUP_ALLOWANCE_S = 20.0  # interpreter + numpy import, before the program's own clock starts
MAX_STDOUT_BYTES = 4 << 20
MAX_STDERR_BYTES = 64 << 10
WORKER_ENV = {
    "PATH": "/usr/bin:/bin",
    "LC_ALL": "C.UTF-8",
    # One BLAS thread: no helper threads to account for, and 2-core machines stay responsive.
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}

WORKER_REASONS = frozenset(("missing_function", "malformed_output", "memory_limit", "recursion_limit", "exception"))
REQUIRED_FUNCTIONS = ("estimate_parameters", "generate_trajectory")

# Mirrors SAFE_BUILTIN_NAMES in _sandbox_worker.py (the worker stays standalone); print is a no-op there.
SAFE_BUILTIN_NAMES = frozenset((
    "abs", "all", "any", "bool", "callable", "chr", "complex", "dict", "divmod", "enumerate",
    "filter", "float", "frozenset", "hash", "int", "isinstance", "iter", "len", "list", "map",
    "max", "min", "next", "ord", "pow", "range", "repr", "reversed", "round", "set", "slice",
    "sorted", "str", "sum", "tuple", "zip", "print",
    "ArithmeticError", "AssertionError", "Exception", "FloatingPointError", "IndexError",
    "KeyError", "LookupError", "NotImplementedError", "OverflowError", "RuntimeError",
    "StopIteration", "TypeError", "ValueError", "ZeroDivisionError",
))

# Named in refusals so the author learns why; none of them is reachable at run time anyway.
FORBIDDEN_NAMES = frozenset((
    "open", "exec", "eval", "compile", "getattr", "setattr", "delattr", "hasattr", "globals",
    "locals", "vars", "dir", "input", "breakpoint", "help", "memoryview", "type", "object",
    "super", "classmethod", "staticmethod", "property", "exit", "quit", "copyright", "credits",
    "license", "id", "format", "bytearray", "bytes", "issubclass", "np", "math",
))

# Attributes refused on any object: string-driven attribute access, file and OS access through
# numpy, raw memory, and introspection of frames, generators, coroutines, tracebacks and code.
FORBIDDEN_ATTRIBUTES = frozenset((
    "format", "format_map", "mro", "tofile", "dump", "dumps", "ctypes", "resize", "setflags",
    "load", "loads", "save", "savez", "savez_compressed", "savetxt", "fromfile", "fromregex",
    "memmap", "lib", "ctypeslib", "f2py", "testing", "distutils", "DataSource", "genfromtxt",
    "loadtxt", "open", "system", "popen", "modules", "builtins", "with_traceback",
))
FORBIDDEN_ATTRIBUTE_PREFIXES = ("_", "f_", "gi_", "cr_", "ag_", "tb_", "co_", "im_", "func_")

NUMPY_NAMES = frozenset("""
array asarray zeros zeros_like ones ones_like full full_like eye identity arange linspace
logspace geomspace meshgrid stack vstack hstack dstack column_stack concatenate append repeat
tile reshape ravel transpose swapaxes moveaxis expand_dims squeeze flip fliplr flipud roll rot90
where clip abs absolute sign sqrt cbrt square exp exp2 log log2 log10 log1p expm1 power
sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh arctanh hypot deg2rad
rad2deg degrees radians unwrap floor ceil round around rint trunc fix mod fmod remainder maximum
minimum fmax fmin add subtract multiply divide true_divide floor_divide negative reciprocal
sum nansum prod cumsum cumprod mean nanmean average median std var min max amin amax nanmin
nanmax argmin argmax argsort sort ptp percentile quantile dot vdot inner outer cross matmul
tensordot einsum trace diag diagonal triu tril allclose isclose array_equal isfinite isnan isinf
nan_to_num any all count_nonzero nonzero flatnonzero argwhere unique interp diff ediff1d gradient
polyfit polyval convolve searchsorted digitize histogram copysign signbit logical_and logical_or
logical_not logical_xor pi e inf nan newaxis euler_gamma float64 float32 int64 int32 bool_ dtype
""".split())
# Usable only where they name a type (annotations, isinstance): np.ndarray(buffer=...) could
# build an object array from raw bytes.
NUMPY_TYPE_NAMES = frozenset(("ndarray", "integer", "floating", "number", "generic"))
NUMPY_SUBMODULES = {
    "linalg": frozenset("""norm inv pinv det solve lstsq svd eig eigh eigvals eigvalsh qr cholesky
        matrix_rank matrix_power multi_dot cross LinAlgError""".split()),
}
MATH_NAMES = frozenset(name for name in dir(math) if not name.startswith("_"))

ALLOWED_NODES = (
    ast.Module, ast.Expr, ast.Assign, ast.AugAssign, ast.AnnAssign, ast.FunctionDef, ast.Return,
    ast.If, ast.For, ast.While, ast.Break, ast.Continue, ast.Pass, ast.Try, ast.ExceptHandler,
    ast.Raise, ast.Assert, ast.Delete, ast.Import, ast.ImportFrom, ast.alias, ast.arguments,
    ast.arg, ast.keyword, ast.Name, ast.Constant, ast.Attribute, ast.Subscript, ast.Slice,
    ast.Starred, ast.List, ast.Tuple, ast.Dict, ast.Set, ast.ListComp, ast.SetComp, ast.DictComp,
    ast.GeneratorExp, ast.comprehension, ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare,
    ast.IfExp, ast.Call, ast.NamedExpr, ast.JoinedStr, ast.FormattedValue, ast.Lambda,
    ast.expr_context, ast.operator, ast.unaryop, ast.boolop, ast.cmpop,
)
NODE_HINTS = {
    ast.ClassDef: "class definitions", ast.With: "'with' blocks", ast.AsyncWith: "async code",
    ast.AsyncFunctionDef: "async code", ast.AsyncFor: "async code", ast.Await: "async code",
    ast.Global: "'global'", ast.Nonlocal: "'nonlocal'", ast.Yield: "generators ('yield')",
    ast.YieldFrom: "generators ('yield')", ast.Match: "'match' statements",
}


class SandboxError(ValueError):
    """Trajectory code was refused, failed, exceeded a limit or returned malformed output.

    ``reason`` is one of: refused, syntax_error, missing_function, exception, memory_limit,
    recursion_limit, cpu_limit, timeout, malformed_output, crashed, worker_error, bad_props.
    """

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


def run_trajectory_code(source: str, props: dict, timeout_s: float = 2.0) -> list[list[float]]:
    """Check, run and validate trajectory code; the slave poses in the master frame.

    ``timeout_s`` bounds the program's own run (wall clock, and CPU rounded up to whole
    seconds); interpreter start-up has its own allowance.
    """
    if not timeout_s > 0:
        raise ValueError(f"timeout_s must be positive, got {timeout_s}")
    check_source(source)
    raw = _run_in_worker(source, props, timeout_s=timeout_s, cpu_limit_s=max(1.0, math.ceil(timeout_s)))
    return validate_trajectory(raw)


def check_source(source: str) -> None:
    """Refuse (SandboxError) code outside the allow-list; returns None for acceptable code."""
    if not isinstance(source, str):
        raise SandboxError("refused", "trajectory code must be a string")
    if len(source) > MAX_SOURCE_CHARS:
        raise SandboxError("refused", f"code of {len(source)} characters; at most {MAX_SOURCE_CHARS}")
    try:
        tree = ast.parse(source, filename="<trajectory_code>", mode="exec")
    except SyntaxError as error:
        raise SandboxError("syntax_error", f"{error.msg} (line {error.lineno})") from None
    except (ValueError, MemoryError, RecursionError) as error:  # null bytes, parser stack overflow
        raise SandboxError("syntax_error", f"cannot parse: {type(error).__name__} {error}") from None
    _AllowList(tree).check()
    defined = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    missing = [name for name in REQUIRED_FUNCTIONS if name not in defined]
    if missing:
        raise SandboxError("missing_function", f"no top-level definition of {', '.join(missing)}")


def validate_trajectory(poses: Any) -> list[list[float]]:
    """A non-empty list (<= 2000) of finite, bounded 7-vectors with quaternions normalised."""
    if not isinstance(poses, list) or not poses:
        raise SandboxError("malformed_output", "the trajectory must be a non-empty list of poses")
    if len(poses) > MAX_POSES:
        raise SandboxError("malformed_output", f"{len(poses)} poses; at most {MAX_POSES}")
    clean = []
    for index, pose in enumerate(poses):
        if not isinstance(pose, list) or len(pose) != 7:
            raise SandboxError("malformed_output", f"pose {index} is not [x, y, z, qx, qy, qz, qw]")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pose):
            raise SandboxError("malformed_output", f"pose {index} holds a non-finite or non-numeric value")
        position, quaternion = [float(v) for v in pose[:3]], [float(v) for v in pose[3:]]
        if max(abs(v) for v in position) > MAX_POSITION_M:
            raise SandboxError("malformed_output", f"pose {index} position {position} is beyond {MAX_POSITION_M} m")
        norm = math.sqrt(sum(v * v for v in quaternion))
        if not QUATERNION_NORM_RANGE[0] <= norm <= QUATERNION_NORM_RANGE[1]:
            raise SandboxError("malformed_output", f"pose {index} quaternion norm {norm:.3g} is not close to 1")
        clean.append(position + [v / norm for v in quaternion])
    return clean


def isolation_report(timeout_s: float = 2.0) -> dict:
    """What the worker could put in place on this machine: seccomp, uid, network namespace."""
    source = "def estimate_parameters(props):\n    return {}\n\ndef generate_trajectory(params, props):\n    return [[0, 0, 0, 0, 0, 0, 1]]\n"
    facts: dict = {}
    _run_in_worker(source, {}, timeout_s=timeout_s, cpu_limit_s=1.0, facts=facts)
    return facts


class _AllowList:
    """One pass over the tree; every node must be of an allowed kind and use allowed names."""

    def __init__(self, tree: ast.Module):
        self.tree = tree
        self.parents: dict[ast.AST, ast.AST] = {}
        for parent in ast.walk(tree):
            for child in ast.iter_child_nodes(parent):
                self.parents[child] = parent
        self.bound = self._bound_names()
        self.type_positions = self._type_positions()

    def check(self) -> None:
        for node in ast.walk(self.tree):
            if not isinstance(node, ALLOWED_NODES):
                hint = NODE_HINTS.get(type(node), type(node).__name__)
                self._refuse(node, f"{hint} not allowed")
            check = getattr(self, f"_check_{type(node).__name__}", None)
            if check is not None:
                check(node)

    def _bound_names(self) -> set[str]:
        bound: set[str] = set()
        for node in ast.walk(self.tree):
            if isinstance(node, ast.Name) and not isinstance(node.ctx, ast.Load):
                bound.add(node.id)
            elif isinstance(node, ast.FunctionDef):
                bound.add(node.name)
            elif isinstance(node, ast.arg):
                bound.add(node.arg)
            elif isinstance(node, ast.ExceptHandler) and node.name:
                bound.add(node.name)
            elif isinstance(node, ast.alias):
                bound.add(node.asname or node.name)
        return bound

    def _type_positions(self) -> set[int]:
        """Nodes that only name a type: annotations (outside calls) and isinstance's classes."""
        roots: list[ast.AST] = []
        for node in ast.walk(self.tree):
            if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
                roots.append(node.annotation)
            elif isinstance(node, ast.FunctionDef) and node.returns is not None:
                roots.append(node.returns)
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id == "isinstance" and len(node.args) == 2):
                classes = node.args[1]
                roots.extend(classes.elts if isinstance(classes, ast.Tuple) else [classes])
        positions: set[int] = set()
        while roots:
            node = roots.pop()
            positions.add(id(node))
            if not isinstance(node, ast.Call):  # a call inside an annotation runs at definition time
                roots.extend(ast.iter_child_nodes(node))
        return positions

    def _refuse(self, node: ast.AST, message: str) -> None:
        line = getattr(node, "lineno", None)
        raise SandboxError("refused", f"{message}" + (f" (line {line})" if line else ""))

    def _check_identifier(self, node: ast.AST, name: str, what: str) -> None:
        if name.startswith("_"):
            self._refuse(node, f"{what} {name!r}: names starting with '_' are not allowed")
        if not name.isascii():
            self._refuse(node, f"{what} {name!r}: only ASCII identifiers are allowed")

    def _check_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            if (alias.name, alias.asname) not in (("numpy", "np"), ("math", None)):
                shown = alias.name + (f" as {alias.asname}" if alias.asname else "")
                self._refuse(node, f"'import {shown}': only 'import numpy as np' and 'import math' are allowed")

    def _check_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.module != "math" or node.level:
            self._refuse(node, f"'from {node.module} import ...': only 'from math import ...' is allowed")
        for alias in node.names:
            if alias.name not in MATH_NAMES:
                self._refuse(node, f"'from math import {alias.name}' is not allowed")
            self._check_identifier(node, alias.asname or alias.name, "name")
            if (alias.asname or alias.name) in FORBIDDEN_NAMES | SAFE_BUILTIN_NAMES:
                self._refuse(node, f"'from math import {alias.name}' would shadow {(alias.asname or alias.name)!r}")

    def _check_Name(self, node: ast.Name) -> None:
        self._check_identifier(node, node.id, "name")
        if node.id in ("np", "math"):
            if not isinstance(node.ctx, ast.Load):
                self._refuse(node, f"rebinding {node.id!r} is not allowed")
            parent = self.parents.get(node)
            if not (isinstance(parent, ast.Attribute) and parent.value is node):
                self._refuse(node, f"{node.id!r} may only be used as {node.id}.<function>")
            return
        if node.id in FORBIDDEN_NAMES:
            self._refuse(node, f"{node.id!r} is not allowed")
        if isinstance(node.ctx, ast.Load) and node.id not in SAFE_BUILTIN_NAMES | self.bound:
            self._refuse(node, f"{node.id!r} is not defined here (available builtins: {', '.join(sorted(SAFE_BUILTIN_NAMES))})")

    def _check_Attribute(self, node: ast.Attribute) -> None:
        attr = node.attr
        if attr.startswith(FORBIDDEN_ATTRIBUTE_PREFIXES) or attr in FORBIDDEN_ATTRIBUTES:
            self._refuse(node, f"attribute {attr!r} is not allowed")
        if not attr.isascii():
            self._refuse(node, f"attribute {attr!r}: only ASCII identifiers are allowed")
        if not isinstance(node.ctx, ast.Load):
            self._refuse(node, f"assigning or deleting attribute {attr!r} is not allowed")
        base = node.value
        if isinstance(base, ast.Name) and base.id == "math" and attr not in MATH_NAMES:
            self._refuse(node, f"math.{attr} is not available")
        if isinstance(base, ast.Name) and base.id == "np":
            if attr in NUMPY_SUBMODULES:
                parent = self.parents.get(node)
                if not (isinstance(parent, ast.Attribute) and parent.value is node
                        and parent.attr in NUMPY_SUBMODULES[attr]):
                    self._refuse(node, f"np.{attr} may only be used as np.{attr}.<function> of: "
                                       f"{', '.join(sorted(NUMPY_SUBMODULES[attr]))}")
            elif attr in NUMPY_TYPE_NAMES and id(node) in self.type_positions:
                pass
            elif attr not in NUMPY_NAMES:
                self._refuse(node, f"np.{attr} is not in the allowed numpy functions")

    def _check_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._check_identifier(node, node.name, "function")
        if node.name in FORBIDDEN_NAMES | SAFE_BUILTIN_NAMES:
            self._refuse(node, f"a function may not be named {node.name!r}")
        if node.decorator_list:
            self._refuse(node, "decorators are not allowed")

    def _check_Lambda(self, node: ast.Lambda) -> None:
        if node.args.defaults or any(d is not None for d in node.args.kw_defaults):
            self._refuse(node, "lambda default arguments are not allowed")

    def _check_arg(self, node: ast.arg) -> None:
        self._check_identifier(node, node.arg, "argument")
        if node.arg in FORBIDDEN_NAMES:
            self._refuse(node, f"an argument may not be named {node.arg!r}")

    def _check_keyword(self, node: ast.keyword) -> None:
        if node.arg is not None:
            self._check_identifier(node, node.arg, "keyword")

    def _check_ExceptHandler(self, node: ast.ExceptHandler) -> None:
        if node.name:
            self._check_identifier(node, node.name, "name")
            if node.name in FORBIDDEN_NAMES:
                self._refuse(node, f"an exception may not be bound to {node.name!r}")


@lru_cache(maxsize=1)
def _worker_environment() -> tuple[tuple[str, ...], tuple[tuple[str, str], ...], bool]:
    """Import paths for numpy (and pyseccomp), resolved libraries, and whether seccomp is usable."""
    numpy_spec = importlib.util.find_spec("numpy")
    if numpy_spec is None or numpy_spec.origin is None:
        raise SandboxError("worker_error", "numpy is not importable")
    paths = [str(Path(numpy_spec.origin).parent.parent)]
    libraries = {}
    seccomp_spec = importlib.util.find_spec("pyseccomp")
    seccomp_library = ctypes.util.find_library("seccomp")
    use_seccomp = seccomp_spec is not None and seccomp_spec.origin is not None and seccomp_library is not None
    if use_seccomp:
        paths.append(str(Path(seccomp_spec.origin).parent))
        libraries = {"seccomp": seccomp_library, "c": ctypes.util.find_library("c") or "libc.so.6"}
    unique_paths = tuple(dict.fromkeys(paths))
    return unique_paths, tuple(libraries.items()), use_seccomp


def _run_in_worker(source: str, props: dict, *, timeout_s: float, cpu_limit_s: float,
                   memory_bytes: int = MEMORY_LIMIT_BYTES, isolate: bool = True,
                   seccomp: bool = True, facts: dict | None = None) -> Any:
    """Run source in the worker WITHOUT the AST check (callers check first; tests probe the
    process layers one by one: ``isolate`` = network namespace + uid nobody when root,
    ``seccomp`` = the syscall filter when available). Returns the worker's poses, unvalidated."""
    paths, libraries, seccomp_available = _worker_environment()
    use_seccomp = seccomp and seccomp_available
    try:
        request = json.dumps({
            "source": source, "props": props, "cpu_limit_s": cpu_limit_s, "memory_bytes": memory_bytes,
            "paths": list(paths), "libraries": dict(libraries), "seccomp": use_seccomp, "isolate": isolate,
        }, default=_jsonable, allow_nan=False).encode()
    except (TypeError, ValueError) as error:
        raise SandboxError("bad_props", f"props are not JSON-serialisable: {error}") from None
    process = subprocess.Popen(
        [sys.executable, "-I", "-S", "-B", str(WORKER_PATH)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env=WORKER_ENV, cwd="/", start_new_session=True, close_fds=True,
    )
    exchange = _Exchange(process, request, timeout_s)
    exchange.run()
    if facts is not None:
        facts.update(exchange.facts or {})
    return _interpret(exchange, timeout_s)


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


class _Exchange:
    """Feeds the request, reads bounded output, enforces the deadlines, always reaps the worker."""

    def __init__(self, process: subprocess.Popen, request: bytes, timeout_s: float):
        self.process, self.request, self.timeout_s = process, request, timeout_s
        self.stdout, self.stderr = bytearray(), bytearray()
        self.facts: dict | None = None
        self.timed_out = self.overflow = self.killed = False
        self.returncode: int | None = None

    def run(self) -> None:
        try:
            self._pump()
        finally:
            if self.process.poll() is None:
                self._kill()
            self.returncode = self.process.wait()
            for stream in (self.process.stdin, self.process.stdout, self.process.stderr):
                if stream is not None and not stream.closed:
                    stream.close()

    def _kill(self) -> None:
        self.killed = True
        try:
            os.killpg(self.process.pid, signal.SIGKILL)  # the worker leads its own session
        except ProcessLookupError:
            pass

    def _pump(self) -> None:
        deadline = time.monotonic() + STARTUP_ALLOWANCE_S
        pending = memoryview(self.request)
        with selectors.DefaultSelector() as selector:
            for stream, events in ((self.process.stdin, selectors.EVENT_WRITE),
                                   (self.process.stdout, selectors.EVENT_READ),
                                   (self.process.stderr, selectors.EVENT_READ)):
                os.set_blocking(stream.fileno(), False)
                selector.register(stream, events)
            while selector.get_map():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.timed_out = True
                    return
                for key, _ in selector.select(remaining):
                    stream = key.fileobj
                    if stream is self.process.stdin:
                        try:
                            written = os.write(stream.fileno(), pending[:65536])
                        except BlockingIOError:
                            written = 0
                        except BrokenPipeError:  # the worker died early; its exit says why
                            written, pending = 0, pending[:0]
                        pending = pending[written:]
                        if not pending:
                            selector.unregister(stream)
                            stream.close()
                        continue
                    chunk = os.read(stream.fileno(), 65536)
                    if not chunk:
                        selector.unregister(stream)
                        continue
                    if stream is self.process.stderr:
                        self.stderr += chunk[: max(0, MAX_STDERR_BYTES - len(self.stderr))]
                        continue
                    self.stdout += chunk
                    if len(self.stdout) > MAX_STDOUT_BYTES:
                        self.overflow = True
                        return
                    if self.facts is None and b"\n" in self.stdout:
                        line, _, rest = bytes(self.stdout).partition(b"\n")
                        self.facts = _parse_facts(line)
                        self.stdout = bytearray(rest)
                        deadline = time.monotonic() + self.timeout_s  # the program's own clock
            # Streams closed; the process may linger (it could close them itself).
            remaining = max(0.0, deadline - time.monotonic())
            try:
                self.process.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                self.timed_out = True


def _parse_facts(line: bytes) -> dict:
    try:
        facts = json.loads(line)
    except ValueError:
        return {"ready": False}
    return facts if isinstance(facts, dict) else {"ready": False}


def _interpret(exchange: _Exchange, timeout_s: float) -> Any:
    stderr_tail = exchange.stderr[-600:].decode("utf-8", "replace").strip()
    ready = bool(exchange.facts and exchange.facts.get("ready"))
    if exchange.timed_out:
        if not ready:
            raise SandboxError("worker_error", f"the worker did not start within {STARTUP_ALLOWANCE_S:g} s")
        raise SandboxError("timeout", f"the trajectory code ran longer than {timeout_s:g} s (wall clock)")
    if exchange.overflow:
        raise SandboxError("malformed_output", f"the worker wrote more than {MAX_STDOUT_BYTES} bytes")
    code = exchange.returncode
    if code in (-signal.SIGXCPU, -signal.SIGKILL) and ready:
        raise SandboxError("cpu_limit", "the trajectory code exceeded its CPU-time limit")
    if code != 0 or not ready:
        if not ready:
            raise SandboxError("worker_error", f"the worker failed to start (exit {code}): {stderr_tail}")
        raise SandboxError("crashed", f"the worker died ({_describe_exit(code)}): {stderr_tail}")
    try:
        result = json.loads(bytes(exchange.stdout))
    except (ValueError, RecursionError):
        raise SandboxError("malformed_output", "the worker's result is not valid JSON") from None
    if not isinstance(result, dict) or not isinstance(result.get("ok"), bool):
        raise SandboxError("malformed_output", "the worker's result has the wrong form")
    if not result["ok"]:
        reason = result.get("reason")
        reason = reason if reason in WORKER_REASONS else "exception"
        raise SandboxError(reason, str(result.get("message", ""))[:1000])
    return result.get("poses")


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"
