"""mutmut for numba kernels: ``python -m scripts.mutmut_numba run`` (what ``scripts/mutation.sh`` runs).

mutmut 3 leaves decorated functions alone, and every function of :mod:`tether_env.physics.core` is
``@njit``; and a compiled function could not call mutmut's trampolines anyway. So this entry point

* sets ``NUMBA_DISABLE_JIT=1`` before numba is imported: ``njit`` then returns the plain Python function,
  and the trampolines (Python) switch between the original and the mutants at every call;
* lets mutmut mutate functions whose only decorators are ``njit``/``jit`` (the decorator's arguments stay
  unmutated, as mutmut does for any decorator);
* mutates, in the files named in :data:`ONLY_FUNCTIONS`, only the functions listed there (the reward of the
  compiled step, not the rest of :mod:`tether_env.envs.kernels`);

then hands over to mutmut's command line (``run``, ``results``, ``show``, ``export-cicd-stats``, ...). The files
and the tests are configured in ``[tool.mutmut]`` of ``pyproject.toml``.
"""

from __future__ import annotations

import os

os.environ["NUMBA_DISABLE_JIT"] = "1"  # before anything imports numba

import libcst as cst
from mutmut.mutation import file_mutation

#: Decorators that do not stop a function from being mutated (numba's, which NUMBA_DISABLE_JIT turns off).
JIT_DECORATORS = ("njit", "jit")
#: Files (by path suffix) where only these functions are mutated.
ONLY_FUNCTIONS = {"tether_env/envs/kernels.py": frozenset({"reward"})}

_current_file: list[str] = [""]


def _is_jit(decorator: cst.Decorator) -> bool:
    node = decorator.decorator
    if isinstance(node, cst.Call):
        node = node.func
    if isinstance(node, cst.Attribute):  # numba.njit
        node = node.attr
    return isinstance(node, cst.Name) and node.value in JIT_DECORATORS


def _allowed_functions(filename: str) -> frozenset[str] | None:
    path = str(filename).replace(os.sep, "/")
    for suffix, names in ONLY_FUNCTIONS.items():
        if path.endswith(suffix):
            return names
    return None


_original_create = file_mutation.create_mutations
_original_skip = file_mutation.MutationVisitor._skip_node_and_children


def _create_mutations(filename, code, *args, **kwargs):
    _current_file[0] = str(filename)
    return _original_create(filename, code, *args, **kwargs)


def _skip_node_and_children(self, node: cst.CSTNode) -> bool:
    if isinstance(node, cst.FunctionDef):
        allowed = _allowed_functions(_current_file[0])
        if allowed is not None and node.name.value not in allowed:
            return True
        if node.decorators and all(_is_jit(d) for d in node.decorators):
            return _original_skip(self, node.with_changes(decorators=[]))
    return _original_skip(self, node)


file_mutation.create_mutations = _create_mutations
file_mutation.MutationVisitor._skip_node_and_children = _skip_node_and_children


def summary(mutants_dir: str = "mutants") -> str:
    """A markdown table of the verdicts per mutated function (killed, timeout, survived, other), from mutmut's
    ``*.meta`` files under ``mutants_dir``; then the survivors, one per line."""
    import json
    from collections import Counter, defaultdict
    from pathlib import Path

    from mutmut.stats import status_by_exit_code

    counts: dict[str, Counter] = defaultdict(Counter)
    survivors = []
    for meta in sorted(Path(mutants_dir).rglob("*.py.meta")):
        for key, code in json.loads(meta.read_text())["exit_code_by_key"].items():
            status = status_by_exit_code[code]
            function = key.rsplit("__mutmut_", 1)[0]
            counts[function][status] += 1
            if status == "survived":
                survivors.append(key)
    columns = ("killed", "timeout", "survived")
    lines = ["| function | mutants | " + " | ".join(columns) + " | other |", "|---|---|---|---|---|---|"]
    total: Counter = Counter()
    for function, c in sorted(counts.items()):
        total.update(c)
        other = sum(c.values()) - sum(c[k] for k in columns)
        cells = " | ".join(str(c[k]) for k in columns)
        lines.append(f"| `{function}` | {sum(c.values())} | {cells} | {other} |")
    other = sum(total.values()) - sum(total[k] for k in columns)
    cells = " | ".join(str(total[k]) for k in columns)
    lines.append(f"| all | {sum(total.values())} | {cells} | {other} |")
    return "\n".join([*lines, "", *survivors])


def main() -> None:
    """mutmut's command line, with the patches above; ``summary`` prints :func:`summary`."""
    import sys

    if sys.argv[1:2] == ["summary"]:
        print(summary(*sys.argv[2:3]))
        return
    from mutmut.__main__ import cli

    cli()


if __name__ == "__main__":
    main()
