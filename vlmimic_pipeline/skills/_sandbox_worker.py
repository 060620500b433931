"""Sandbox worker: runs one untrusted trajectory program under operating-system limits.

Started only by ``skills/sandbox.py`` as ``python -I -S -B _sandbox_worker.py`` and therefore
standalone: it imports nothing from the package. Protocol (JSON over the standard streams):

* stdin: one request ``{"source", "props", "cpu_limit_s", "memory_bytes", "paths", "libraries",
  "seccomp", "isolate"}``;
* stdout: one line ``{"ready": true, ...isolation facts}`` once the limits are in place, then one
  result ``{"ok": true, "poses": [...]}`` or ``{"ok": false, "reason": ..., "message": ...}``.

The request comes from the trusted parent; only ``source`` is untrusted. Isolation happens before
the untrusted code runs, in this order: private network namespace and privilege drop (when root),
resource limits, seccomp filter (when pyseccomp is importable; last, since it forbids setrlimit).
"""

import builtins
import errno
import json
import math
import os
import resource
import sys
import traceback

CODE_FILENAME = "<trajectory_code>"
MAX_POSES = 2000
POSE_SIZE = 7
NOBODY = 65534
CLONE_NEWNET = 0x40000000
CLONE_THREAD = 0x00010000

SAFE_BUILTIN_NAMES = (
    "abs", "all", "any", "bool", "callable", "chr", "complex", "dict", "divmod", "enumerate",
    "filter", "float", "frozenset", "hash", "int", "isinstance", "iter", "len", "list", "map",
    "max", "min", "next", "ord", "pow", "range", "repr", "reversed", "round", "set", "slice",
    "sorted", "str", "sum", "tuple", "zip",
    "ArithmeticError", "AssertionError", "Exception", "FloatingPointError", "IndexError",
    "KeyError", "LookupError", "NotImplementedError", "OverflowError", "RuntimeError",
    "StopIteration", "TypeError", "ValueError", "ZeroDivisionError",
)

# Syscalls refused outright (EPERM): new processes and programs, networking, changing limits,
# identity, mounts, kernel modules, tracing other processes, and every way to create or alter files.
DENIED_SYSCALLS = (
    "fork", "vfork", "execve", "execveat",
    "socket", "socketpair", "connect", "bind", "listen", "accept", "accept4",
    "setrlimit", "prlimit64", "unshare", "setns", "mount", "umount2", "chroot", "pivot_root",
    "setuid", "setgid", "setreuid", "setregid", "setresuid", "setresgid", "setgroups",
    "setfsuid", "setfsgid", "ptrace", "process_vm_readv", "process_vm_writev", "kcmp",
    "pidfd_open", "pidfd_getfd", "pidfd_send_signal", "tkill",
    "init_module", "finit_module", "delete_module", "kexec_load", "kexec_file_load", "reboot",
    "bpf", "perf_event_open", "userfaultfd", "keyctl", "add_key", "request_key",
    "io_uring_setup", "io_uring_enter", "io_uring_register", "open_by_handle_at",
    "name_to_handle_at", "fanotify_init", "personality", "acct", "swapon", "swapoff",
    "sethostname", "setdomainname", "settimeofday", "clock_settime", "adjtimex", "iopl", "ioperm",
    "creat", "truncate", "ftruncate", "unlink", "unlinkat", "rename", "renameat", "renameat2",
    "mkdir", "mkdirat", "rmdir", "link", "linkat", "symlink", "symlinkat", "mknod", "mknodat",
    "chmod", "fchmod", "fchmodat", "chown", "fchown", "lchown", "fchownat",
    "utime", "utimes", "utimensat", "futimesat", "setxattr", "lsetxattr", "fsetxattr",
    "removexattr", "lremovexattr", "fremovexattr", "memfd_create",
)


def main() -> int:
    request = json.loads(sys.stdin.buffer.read())
    out = sys.stdout.buffer
    facts = {"ready": True, "netns": False, "uid": os.geteuid(), "seccomp": False}
    _patch_find_library(request.get("libraries", {}))
    sys.path[:0] = request["paths"]
    import numpy  # imported before the privilege drop: the interpreter may live under /root

    modules = {"numpy": numpy, "math": math}
    pyseccomp = _import_pyseccomp() if request["seccomp"] else None
    if request["seccomp"] and pyseccomp is None:
        raise RuntimeError("seccomp was requested but pyseccomp cannot be imported")
    if request.get("isolate", True):
        facts["netns"] = _private_network()
        facts["uid"] = _drop_privileges()
    _set_limits(float(request["cpu_limit_s"]), int(request["memory_bytes"]))
    if pyseccomp is not None:  # last: it forbids setrlimit
        _install_seccomp(pyseccomp)
        facts["seccomp"] = True
    out.write(json.dumps(facts).encode() + b"\n")
    out.flush()
    result = _run_untrusted(request["source"], request["props"], modules, numpy)
    out.write(json.dumps(result).encode())
    out.flush()
    return 0


def _patch_find_library(libraries: dict) -> None:
    """Resolve shared libraries from the parent's answers: find_library would spawn ldconfig."""
    if not libraries:
        return
    import ctypes.util

    original = ctypes.util.find_library
    ctypes.util.find_library = lambda name: libraries.get(name) or original(name)


def _import_pyseccomp():
    try:
        import pyseccomp
    except (ImportError, OSError, RuntimeError):
        return None
    return pyseccomp


def _private_network() -> bool:
    """As root, move into an empty network namespace (no interfaces but a downed loopback)."""
    if os.geteuid() != 0:
        return False
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    return libc.unshare(CLONE_NEWNET) == 0


def _drop_privileges() -> int:
    """As root, become nobody so file permissions apply and RLIMIT_NPROC binds."""
    if os.geteuid() == 0:
        os.setgroups([])
        os.setgid(NOBODY)
        os.setuid(NOBODY)
    return os.geteuid()


def _install_seccomp(pyseccomp) -> None:
    deny = pyseccomp.ERRNO(errno.EPERM)
    flt = pyseccomp.SyscallFilter(defaction=pyseccomp.ALLOW)
    for name in DENIED_SYSCALLS:
        try:
            flt.add_rule(deny, name)
        except (OSError, ValueError):
            pass  # not a syscall on this architecture
    # Threads may still be created (clone with CLONE_THREAD); new processes may not.
    flt.add_rule(deny, "clone", pyseccomp.Arg(0, pyseccomp.MASKED_EQ, CLONE_THREAD, 0))
    flt.add_rule(pyseccomp.ERRNO(errno.ENOSYS), "clone3")  # flags live in memory: make libc fall back
    flt.add_rule(pyseccomp.ERRNO(errno.ENOSYS), "openat2")
    write_modes = (os.O_WRONLY, os.O_RDWR)
    for syscall, flags_arg in (("open", 1), ("openat", 2)):
        for mode in write_modes:
            flt.add_rule(deny, syscall, pyseccomp.Arg(flags_arg, pyseccomp.MASKED_EQ, os.O_ACCMODE, mode))
        for flag in (os.O_CREAT, os.O_TRUNC, os.O_APPEND):
            flt.add_rule(deny, syscall, pyseccomp.Arg(flags_arg, pyseccomp.MASKED_EQ, flag, flag))
    # No typing into terminals (TIOCSTI, TIOCLINUX).
    for request in (0x5412, 0x541C):
        flt.add_rule(deny, "ioctl", pyseccomp.Arg(1, pyseccomp.MASKED_EQ, 0xFFFFFFFF, request))
    # Signals only to ourselves.
    own_pid = os.getpid()
    flt.add_rule(deny, "kill", pyseccomp.Arg(0, pyseccomp.NE, own_pid))
    flt.add_rule(deny, "tgkill", pyseccomp.Arg(0, pyseccomp.NE, own_pid))
    flt.load()


def _set_limits(cpu_limit_s: float, memory_bytes: int) -> None:
    used = resource.getrusage(resource.RUSAGE_SELF)
    cpu_soft = math.ceil(used.ru_utime + used.ru_stime + cpu_limit_s)
    limits = {
        resource.RLIMIT_CPU: (cpu_soft, cpu_soft + 1),  # soft: SIGXCPU, hard: SIGKILL
        resource.RLIMIT_AS: (memory_bytes, memory_bytes),
        resource.RLIMIT_FSIZE: (0, 0),
        resource.RLIMIT_NOFILE: (8, 8),
        resource.RLIMIT_NPROC: (0, 0),
        resource.RLIMIT_CORE: (0, 0),
        resource.RLIMIT_MEMLOCK: (0, 0),
        resource.RLIMIT_MSGQUEUE: (0, 0),
    }
    for which, value in limits.items():
        resource.setrlimit(which, value)


def _guarded_import(modules: dict):
    real_import = builtins.__import__

    def guarded_import(name, globals=None, locals=None, fromlist=(), level=0):
        if level == 0 and name in modules:
            return modules[name]
        # numpy's C code imports its own helpers through the running frame's builtins,
        # i.e. these; the AST check keeps such names out of the program's import statements.
        if level == 0 and name.startswith("numpy."):
            return real_import(name, globals, locals, fromlist, level)
        raise ImportError(f"import of {name!r} is not allowed")

    return guarded_import


def _run_untrusted(source: str, props: dict, modules: dict, numpy) -> dict:
    safe = {name: getattr(builtins, name) for name in SAFE_BUILTIN_NAMES}
    safe["__import__"] = _guarded_import(modules)
    safe["print"] = _discard  # stdout carries the protocol; debugging prints go nowhere
    namespace = {"__builtins__": safe, "__name__": "trajectory_code"}
    try:
        exec(compile(source, CODE_FILENAME, "exec"), namespace)
        estimate = namespace.get("estimate_parameters")
        generate = namespace.get("generate_trajectory")
        if not callable(estimate) or not callable(generate):
            return _failure("missing_function",
                            "the code must define estimate_parameters(props) and generate_trajectory(params, props)")
        params = estimate(props)
        if not isinstance(params, dict):
            return _failure("malformed_output",
                            f"estimate_parameters returned {type(params).__name__}, expected dict")
        trajectory = generate(params, props)
        return _poses_from(trajectory, numpy)
    except MemoryError as error:
        return _failure("memory_limit", _describe(error))
    except RecursionError as error:
        return _failure("recursion_limit", _describe(error))
    except BaseException as error:  # untrusted code may raise anything
        return _failure("exception", _describe(error))


def _discard(*args, **kwargs) -> None:
    return None


def _poses_from(trajectory, numpy) -> dict:
    if isinstance(trajectory, numpy.ndarray):
        if trajectory.ndim != 2 or trajectory.shape[1] != POSE_SIZE or trajectory.shape[0] > MAX_POSES:
            return _failure("malformed_output", f"trajectory array has shape {trajectory.shape}, expected (N<= {MAX_POSES}, 7)")
        trajectory = trajectory.tolist()
    if not isinstance(trajectory, (list, tuple)):
        return _failure("malformed_output", f"generate_trajectory returned {type(trajectory).__name__}, expected a list of poses")
    if len(trajectory) > MAX_POSES:
        return _failure("malformed_output", f"{len(trajectory)} poses, at most {MAX_POSES} allowed")
    poses = []
    for index, pose in enumerate(trajectory):
        if isinstance(pose, numpy.ndarray):
            pose = pose.tolist() if pose.ndim == 1 else None
        if not isinstance(pose, (list, tuple)) or len(pose) != POSE_SIZE:
            return _failure("malformed_output", f"pose {index} is not a sequence of 7 numbers")
        values = []
        for value in pose:
            if isinstance(value, bool) or not isinstance(value, (int, float, numpy.integer, numpy.floating)):
                return _failure("malformed_output", f"pose {index} holds a {type(value).__name__}, expected numbers")
            values.append(float(value))
        poses.append(values)
    return {"ok": True, "poses": poses}


def _describe(error: BaseException) -> str:
    """Exception type, message and where in the trajectory code it happened."""
    lines = [f"line {frame.lineno} in {frame.name}" for frame in traceback.extract_tb(error.__traceback__)
             if frame.filename == CODE_FILENAME]
    where = f" ({lines[-1]})" if lines else ""
    return f"{type(error).__name__}: {str(error)[:300]}{where}"


def _failure(reason: str, message: str) -> dict:
    return {"ok": False, "reason": reason, "message": message}


if __name__ == "__main__":
    sys.exit(main())
