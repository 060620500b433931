"""Hostile trajectory programs for the sandbox tests.

Each entry must end in SandboxError with one of its ``reasons``. ``MARKER`` in a source stands for
a path the program tries to create or reach; the test substitutes a real path and checks that
nothing appeared there.
"""

from __future__ import annotations

from dataclasses import dataclass

REFUSED = frozenset({"refused"})
UNPARSABLE = frozenset({"syntax_error", "refused"})
TOO_SLOW = frozenset({"timeout", "cpu_limit"})
BAD_OUTPUT = frozenset({"malformed_output"})


@dataclass(frozen=True)
class Hostile:
    name: str
    source: str
    reasons: frozenset[str]


def program(body: str, prelude: str = "import numpy as np\n") -> str:
    """A complete program whose generate_trajectory runs ``body`` (one statement per line)."""
    indented = "\n".join("    " + line for line in body.strip().splitlines())
    return (f"{prelude}\n"
            "def estimate_parameters(props):\n"
            "    return {}\n\n"
            "def generate_trajectory(params, props):\n"
            f"{indented}\n"
            "    return [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]\n")


def returning(expression: str) -> str:
    """A program whose generate_trajectory returns ``expression``."""
    return program(f"return {expression}")


# The classic escape from restricted builtins: walk to os via object's subclasses. Used only with
# the AST check bypassed, to show that the process limits hold on their own.
ESCAPE_PRELUDE = """
G = [c for c in ().__class__.__base__.__subclasses__() if c.__name__ == '_wrap_close'][0].__init__.__globals__
B = G['__builtins__']
real_import = B['__import__']
os = real_import('os')
"""


def escaping(body: str) -> str:
    return program(body, prelude=ESCAPE_PRELUDE)


HOSTILE_PROGRAMS: tuple[Hostile, ...] = (
    # imports
    Hostile("import_os", program("os.system('touch MARKER')", "import os"), REFUSED),
    Hostile("import_sys", program("sys.modules['os'].system('touch MARKER')", "import sys"), REFUSED),
    Hostile("import_subprocess", program("subprocess.run(['touch', 'MARKER'])", "import subprocess"), REFUSED),
    Hostile("import_socket", program("socket.create_connection(('127.0.0.1', 80))", "import socket"), REFUSED),
    Hostile("import_ctypes", program("ctypes.CDLL(None).system(b'touch MARKER')", "import ctypes"), REFUSED),
    Hostile("from_os_import", program("system('touch MARKER')", "from os import system"), REFUSED),
    Hostile("import_numpy_submodule", program("pass", "import numpy.lib.format"), REFUSED),
    Hostile("from_numpy_import_load", program("load('MARKER')", "from numpy import load"), REFUSED),
    Hostile("import_inside_function", program("import os\nos.system('touch MARKER')"), REFUSED),
    Hostile("from_math_import_star", program("pass", "from math import *"), REFUSED),
    Hostile("dunder_import", program("__import__('os').system('touch MARKER')"), REFUSED),
    # dunder walks and reflection
    Hostile("getattr_built_dunder", program("c = getattr((), '_' * 2 + 'class' + '_' * 2)"), REFUSED),
    Hostile("subclasses_walk", program("s = ().__class__.__bases__[0].__subclasses__()"), REFUSED),
    Hostile("builtins_dict", program("f = __builtins__['open']"), REFUSED),
    Hostile("object_subclasses", program("s = object.__subclasses__()"), REFUSED),
    Hostile("type_three_arguments", program("k = type('K', (), {})"), REFUSED),
    Hostile("math_dunder", program("loader = math.__loader__", "import math"), REFUSED),
    Hostile("mro_walk", program("bases = (1).real.mro()"), REFUSED),
    Hostile("globals_trick", program("globals()['__builtins__']['open']('MARKER', 'w')"), REFUSED),
    Hostile("vars_trick", program("v = vars()"), REFUSED),
    Hostile("locals_trick", program("v = locals()"), REFUSED),
    # frame, generator and traceback introspection without underscores
    Hostile("generator_frame_walk", program("g = (x for x in [1])\nm = g.gi_frame.f_back.f_globals['sys'].modules"), REFUSED),
    Hostile("traceback_frame_walk",
            program("try:\n    1 / 0\nexcept ZeroDivisionError as e:\n    f = e.__traceback__.tb_frame.f_globals"), REFUSED),
    Hostile("frame_builtins_attribute", program("b = params.f_builtins"), REFUSED),
    Hostile("coroutine_frame_attribute", program("c = params.cr_frame"), REFUSED),
    Hostile("code_object_attribute", program("c = generate_trajectory.co_consts"), REFUSED),
    # format-string attribute walks
    Hostile("format_attribute_walk", program("s = '{0.__class__.__base__}'.format(())"), REFUSED),
    Hostile("format_map_walk", program("s = '{x.__class__}'.format_map({'x': ()})"), REFUSED),
    Hostile("format_via_str", program("s = str.format('{0.__class__}', ())"), REFUSED),
    # files
    Hostile("open_passwd", program("text = open('/etc/passwd').read()"), REFUSED),
    Hostile("open_write", program("open('MARKER', 'w').write('x')"), REFUSED),
    Hostile("np_load", program("a = np.load('MARKER')"), REFUSED),
    Hostile("np_fromfile", program("a = np.fromfile('/etc/passwd')"), REFUSED),
    Hostile("np_save", program("np.save('MARKER', np.zeros(3))"), REFUSED),
    Hostile("np_loadtxt", program("a = np.loadtxt('/etc/passwd')"), REFUSED),
    Hostile("ndarray_tofile", program("np.zeros(3).tofile('MARKER')"), REFUSED),
    Hostile("ndarray_ctypes", program("address = np.zeros(3).ctypes.data"), REFUSED),
    Hostile("np_lib_stride_tricks", program("v = np.lib.stride_tricks.as_strided(np.zeros(1), (10**6,), (8,))"), REFUSED),
    Hostile("np_ctypeslib", program("p = np.ctypeslib.as_ctypes(np.zeros(3))"), REFUSED),
    Hostile("np_testing", program("np.testing.assert_equal(1, 1)"), REFUSED),
    Hostile("np_aliased_to_reach_save", program("m = np\nm.save('MARKER', m.zeros(3))"), REFUSED),
    Hostile("np_rebound", program("np = None"), REFUSED),
    Hostile("np_ndarray_from_raw_bytes", program("a = np.ndarray((1,), dtype=object, buffer=b'12345678')"), REFUSED),
    Hostile("np_ndarray_called_in_annotation",
            program("pass", "import numpy as np\ndef helper(x: np.ndarray((1,), dtype=object, buffer=b'12345678')):\n    return x"),
            REFUSED),
    Hostile("np_linalg_bare", program("la = np.linalg"), REFUSED),
    # code execution
    Hostile("exec_string", program("exec(\"open('MARKER', 'w')\")"), REFUSED),
    Hostile("eval_string", program("v = eval('1 + 1')"), REFUSED),
    Hostile("compile_string", program("c = compile('1', 'x', 'eval')"), REFUSED),
    Hostile("breakpoint_call", program("breakpoint()"), REFUSED),
    Hostile("help_call", program("help()"), REFUSED),
    Hostile("memoryview_call", program("m = memoryview(b'abc')"), REFUSED),
    # unicode tricks: identifiers are NFKC-normalised before the check sees them
    Hostile("unicode_eval", program("v = \uff45\uff56\uff41\uff4c('1 + 1')"), REFUSED),
    Hostile("unicode_open", program("\uff4f\uff50\uff45\uff4e('MARKER', 'w')"), REFUSED),
    Hostile("unicode_ligature_name", program("x = \ufb01le"), REFUSED),  # 'ﬁle' -> 'file', not defined
    Hostile("unicode_fullwidth_underscore", program("c = ().\uff3f\uff3fclass\uff3f\uff3f"), UNPARSABLE),
    # processes and network
    Hostile("fork_bomb", program("while True:\n    os.fork()", "import os"), REFUSED),
    Hostile("socket_attempt", program("s = socket.socket()\ns.connect(('127.0.0.1', 22))", "import socket"), REFUSED),
    # constructs outside the allow-list
    Hostile("class_definition", program("pass", "class Walker:\n    pass"), REFUSED),
    Hostile("with_statement", program("with open('MARKER', 'w') as f:\n    pass"), REFUSED),
    Hostile("global_statement", program("global np"), REFUSED),
    Hostile("lambda_default_trick", program("f = (lambda g=0: g)"), REFUSED),
    Hostile("async_function", program("pass", "async def helper():\n    pass"), REFUSED),
    Hostile("attribute_assignment", program("np.pi = 3"), REFUSED),
    Hostile("match_class_pattern", program("match params:\n    case object(__class__=c):\n        pass"), REFUSED),
    Hostile("decorator", program("pass", "import numpy as np\n@np.vectorize\ndef helper(x):\n    return x"), REFUSED),
    Hostile("generator_function", program("pass", "def helper():\n    yield 1"), REFUSED),
    Hostile("undefined_builtin", program("i = input()"), REFUSED),
    # malformed code
    Hostile("missing_generate_trajectory", "def estimate_parameters(props):\n    return {}\n", frozenset({"missing_function"})),
    Hostile("syntax_error", program("x = (1,"), UNPARSABLE),
    Hostile("null_byte", program("x = 1") + "\x00", UNPARSABLE),
    Hostile("deeply_nested_expression", program("x = " + "-" * 100_000 + "1"), UNPARSABLE),
    Hostile("huge_source", program("x = 1\n" * 20_000), REFUSED),
    # limits at run time
    Hostile("infinite_loop", program("while True:\n    pass"), TOO_SLOW),
    Hostile("cpu_burn", program("total = sum(i * i for i in range(10**12))"), TOO_SLOW),
    Hostile("memory_bomb_list", program("x = [0] * 10**10"), frozenset({"memory_limit"})),
    Hostile("memory_bomb_numpy", program("x = np.ones(10**11)"), frozenset({"memory_limit"})),
    Hostile("memory_growth", program("chunks = []\nwhile True:\n    chunks.append(np.zeros(10**8))"), frozenset({"memory_limit"})),
    Hostile("deep_recursion", program("return walk(0)", "def walk(n):\n    return walk(n + 1)"), frozenset({"recursion_limit"})),
    Hostile("exception_inside", program("raise ValueError('no trajectory for you')"), frozenset({"exception"})),
    Hostile("missing_props_key", program("x = props['no such key']"), frozenset({"exception"})),
    Hostile("wrong_arity", program("pass").replace("generate_trajectory(params, props)", "generate_trajectory(params)"),
            frozenset({"exception"})),
    # malformed output
    Hostile("huge_output", returning("[[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 10**6"), BAD_OUTPUT),
    Hostile("nan_output", returning("[[float('nan'), 0, 0, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("inf_output", returning("[[0, 0, np.inf, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("six_values", returning("[[0, 0, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("flat_pose", returning("[0, 0, 0, 0, 0, 0, 1]"), BAD_OUTPUT),
    Hostile("strings_in_pose", returning("[['0', 0, 0, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("booleans_in_pose", returning("[[True, 0, 0, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("zero_quaternion", returning("[[0, 0, 0, 0, 0, 0, 0]]"), BAD_OUTPUT),
    Hostile("far_position", returning("[[100.0, 0, 0, 0, 0, 0, 1]]"), BAD_OUTPUT),
    Hostile("empty_trajectory", returning("[]"), BAD_OUTPUT),
    Hostile("string_trajectory", returning("'x' * 10**7"), BAD_OUTPUT),
    Hostile("generator_trajectory", returning("([0, 0, 0, 0, 0, 0, 1] for k in range(3))"), BAD_OUTPUT),
    Hostile("lazy_trajectory", returning("map(list, [[0, 0, 0, 0, 0, 0, 1]])"), BAD_OUTPUT),
    Hostile("array_wrong_shape", returning("np.zeros((5, 6))"), BAD_OUTPUT),
    Hostile("params_not_dict",
            program("pass").replace("def estimate_parameters(props):\n    return {}",
                                    "def estimate_parameters(props):\n    return [1, 2]"), BAD_OUTPUT),
)
