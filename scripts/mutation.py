"""Mutation testing of the modules every number rests on (run through ``scripts/mutation.sh``).

For each target file: parse it, list the one-node mutants below, and for each (or an evenly
spread sample of ``--max``) write the mutated file into a private copy of the work tree, run the
tests mapped to that file there (``pytest -x``, with a timeout), and count the mutant killed when
they fail. The work tree itself is never modified; the copy imports as ``nvsbench.*`` through a
shim package put first on ``PYTHONPATH`` (ahead of the editable install's finder).

Operators, one change per mutant:
  compare   ``<`` ↔ ``<=``, ``>`` ↔ ``>=``, ``==`` ↔ ``!=``, ``is`` ↔ ``is not``,
            ``in`` ↔ ``not in``
  arith     ``+`` ↔ ``-``, ``*`` ↔ ``/``, ``//`` → ``/``, ``%`` → ``//``, ``**`` → ``*``,
            ``&`` ↔ ``|``, also in augmented assignments
  negate    ``not x`` → ``x``, ``-x`` → ``x``, ``and`` ↔ ``or``, ``True`` ↔ ``False``
  constant  integer ``n`` → ``n + 1``, float ``0.0`` → ``1.0``, other floats ``x`` → ``1.1 x``
  return    ``return <expr>`` → ``return None``
Strings, f-strings, annotations and the arguments of ``raise`` are left alone.

A survivor is a mutant no mapped test tells from the real code: a missing test, or an
equivalent mutant (no input can tell). Known equivalents are listed in
``scripts/mutation_equivalent.txt`` (source line, mutation, reason) and reported apart.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EQUIVALENT_FILE = ROOT / "scripts" / "mutation_equivalent.txt"

COMPARE_SWAP = {
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.Is: ast.IsNot,
    ast.IsNot: ast.Is,
    ast.In: ast.NotIn,
    ast.NotIn: ast.In,
}
BINOP_SWAP = {
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.FloorDiv: ast.Div,
    ast.Mod: ast.FloorDiv,
    ast.Pow: ast.Mult,
    ast.BitAnd: ast.BitOr,
    ast.BitOr: ast.BitAnd,
}
SYMBOL = {
    ast.Lt: "<",
    ast.LtE: "<=",
    ast.Gt: ">",
    ast.GtE: ">=",
    ast.Eq: "==",
    ast.NotEq: "!=",
    ast.Is: "is",
    ast.IsNot: "is not",
    ast.In: "in",
    ast.NotIn: "not in",
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.Pow: "**",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.And: "and",
    ast.Or: "or",
}


@dataclass
class Mutant:
    path: str  # relative to the work tree
    line: int
    col: int
    kind: str
    change: str  # e.g. "< -> <="
    source_line: str  # the original line, stripped
    mutated: str = ""  # the whole mutated file
    outcome: str = ""  # killed / survived / timeout / equivalent / invalid
    seconds: float = 0.0

    @property
    def key(self) -> str:
        return f"{self.path} | {self.source_line} | {self.change}"


KEY_FIELDS = ("path", "line", "col", "kind", "change", "source_line")


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes under annotations, f-strings, docstrings and raise statements."""
    skip: set[int] = set()

    def mark(node):
        if node is not None:
            for sub in ast.walk(node):
                skip.add(id(sub))

    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            mark(node.returns)
            for a in node.args.posonlyargs + node.args.args + node.args.kwonlyargs:
                mark(a.annotation)
            for a in (node.args.vararg, node.args.kwarg):
                if a is not None:
                    mark(a.annotation)
        elif isinstance(node, ast.AnnAssign):
            mark(node.annotation)
        elif isinstance(node, (ast.JoinedStr, ast.Raise)):
            mark(node)
    return skip


def _variants(node: ast.AST) -> list[tuple[str, str, ast.AST]]:
    """(kind, change, replacement node) for each mutant of ``node`` itself."""
    out = []
    if isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            new = COMPARE_SWAP.get(type(op))
            if new is not None:
                ops = list(node.ops)
                ops[i] = new()
                repl = ast.Compare(left=node.left, ops=ops, comparators=node.comparators)
                out.append(("compare", f"{SYMBOL[type(op)]} -> {SYMBOL[new]}", repl))
    elif isinstance(node, ast.BinOp):
        new = BINOP_SWAP.get(type(node.op))
        if new is not None:
            repl = ast.BinOp(left=node.left, op=new(), right=node.right)
            out.append(("arith", f"{SYMBOL[type(node.op)]} -> {SYMBOL[new]}", repl))
    elif isinstance(node, ast.AugAssign):
        new = BINOP_SWAP.get(type(node.op))
        if new is not None:
            repl = ast.AugAssign(target=node.target, op=new(), value=node.value)
            out.append(("arith", f"{SYMBOL[type(node.op)]}= -> {SYMBOL[new]}=", repl))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.USub)):
        if not (isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant)):
            name = "not x -> x" if isinstance(node.op, ast.Not) else "-x -> x"
            out.append(("negate", name, node.operand))
    elif isinstance(node, ast.BoolOp):
        new = ast.Or if isinstance(node.op, ast.And) else ast.And
        repl = ast.BoolOp(op=new(), values=node.values)
        out.append(("negate", f"{SYMBOL[type(node.op)]} -> {SYMBOL[new]}", repl))
    elif isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool):
            out.append(("negate", f"{v} -> {not v}", ast.Constant(not v)))
        elif isinstance(v, int):
            out.append(("constant", f"{v} -> {v + 1}", ast.Constant(v + 1)))
        elif isinstance(v, float):
            new_v = 1.0 if v == 0.0 else v * 1.1
            out.append(("constant", f"{v!r} -> {new_v!r}", ast.Constant(new_v)))
    elif isinstance(node, ast.Return) and node.value is not None:
        if not (isinstance(node.value, ast.Constant) and node.value.value is None):
            out.append(("return", "return x -> return None", ast.Return(value=None)))
    return out


def _splice(source_lines: list[str], node: ast.AST, text: str) -> str:
    """The file with ``node``'s span replaced by ``text`` (an expression in parentheses)."""
    lines = list(source_lines)
    first, last = node.lineno - 1, node.end_lineno - 1
    head = lines[first][: node.col_offset]
    tail = lines[last][node.end_col_offset :]
    lines[first : last + 1] = [head + text + tail]
    return "".join(lines)


def mutants_of(path: Path, rel: str) -> list[Mutant]:
    source = path.read_text()
    tree = ast.parse(source)
    reference = ast.dump(tree)
    lines = source.splitlines(keepends=True)
    skip = _skipped_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if id(node) in skip or not hasattr(node, "lineno"):
            continue
        # docstrings: string constants are never mutated, so nothing to skip there
        for kind, change, repl in _variants(node):
            if isinstance(node, ast.stmt):
                text = ast.unparse(repl)
            else:
                text = f"({ast.unparse(repl)})"
            mutated = _splice(lines, node, text)
            try:
                changed = ast.dump(ast.parse(mutated)) != reference
            except SyntaxError:
                continue
            if changed:
                found.append(
                    Mutant(rel, node.lineno, node.col_offset, kind, change,
                           lines[node.lineno - 1].strip(), mutated)
                )  # fmt: skip
    found.sort(key=lambda m: (m.line, m.col, m.change))
    return found


def sample(mutants: list[Mutant], cap: int | None, seed: int) -> list[Mutant]:
    """All mutants, or ``cap`` of them spread over the file (a fixed seed: reproducible)."""
    if cap is None or len(mutants) <= cap:
        return mutants
    picked = random.Random(seed).sample(range(len(mutants)), cap)
    return [mutants[i] for i in sorted(picked)]


def load_equivalent() -> dict[str, str]:
    """``path | source line | change  # reason`` lines → {key: reason}."""
    known = {}
    if EQUIVALENT_FILE.exists():
        for raw in EQUIVALENT_FILE.read_text().splitlines():
            if not raw.strip() or raw.lstrip().startswith("#"):
                continue
            key, _, reason = raw.partition("  # ")
            known[key.strip()] = reason.strip()
    return known


def make_copy(dest: Path) -> Path:
    """The work tree's tracked and unignored files under ``dest``, and a shim package that
    makes ``import nvsbench.X`` load ``dest/X`` (first on PYTHONPATH)."""
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout.split("\0")  # fmt: skip
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    shim = dest / ".mutation_shim" / "nvsbench"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text(f"__path__ = [{str(dest)!r}]\n")
    return dest / ".mutation_shim"


PYTEST_ARGS = ["-x", "-q", "-p", "no:cacheprovider"]
# Imported once by the parent, so that each forked test run starts with them loaded (nvsbench
# itself is never imported by the parent: every run imports the mutated copy afresh).
PRELOAD = ["numpy", "scipy.stats", "skimage.metrics", "torch", "pandas", "yaml", "pytest"]


def preload() -> None:
    import importlib

    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    if any(m == "nvsbench" or m.startswith("nvsbench.") for m in sys.modules):
        raise RuntimeError("mutation: nvsbench imported before forking; the runs would not see "
                           "the mutants")  # fmt: skip


def run_tests(
    copy: Path, env: dict, tests: list[str], timeout: float, fork: bool
) -> tuple[str, float]:
    """Run the tests in ``copy``: "survived" when they pass, else "killed" / "timeout"."""
    start = time.monotonic()
    if not fork:
        cmd = [sys.executable, "-m", "pytest", *PYTEST_ARGS, *tests]
        try:
            proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return "timeout", time.monotonic() - start
        return ("survived" if proc.returncode == 0 else "killed"), time.monotonic() - start
    pid = os.fork()
    if pid == 0:  # the child: a fresh interpreter state but for the preloaded libraries
        code = 3
        try:
            os.setpgid(0, 0)
            os.chdir(copy)
            os.environ.clear()
            os.environ.update(env)
            sys.path[:0] = env["PYTHONPATH"].split(os.pathsep)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            import pytest

            code = int(pytest.main([*PYTEST_ARGS, *tests]))
        finally:
            os._exit(code)
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                ok = os.waitstatus_to_exitcode(status) == 0
                return ("survived" if ok else "killed"), time.monotonic() - start
            if time.monotonic() - start > timeout:
                _kill(pid)
                return "timeout", time.monotonic() - start
            time.sleep(0.05)
    except BaseException:  # interrupted: take the test run (and what it started) down too
        _kill(pid)
        raise


def _kill(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:
        pass


def _in_lines(m: Mutant, spans: list[tuple[int, int]]) -> bool:
    return not spans or any(a <= m.line <= b for a, b in spans)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--target",
        action="append",
        required=True,
        help="'FILE :: PYTEST ARGS' (a module and the tests that cover it); repeatable",
    )
    p.add_argument("--max", type=int, default=None, help="at most this many mutants per module")
    p.add_argument("--seed", type=int, default=0, help="seed of the --max sample")
    p.add_argument("--lines", default="", help="only mutants on these lines, e.g. 10-40,90-99")
    p.add_argument(
        "--rerun",
        default="",
        help="only the mutants that survived in this earlier --out file (after adding tests)",
    )
    p.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    p.add_argument("--no-fork", action="store_true", help="a new interpreter per test run")
    p.add_argument("--out", default="", help="write every mutant's outcome to this JSON file")
    args = p.parse_args(argv)
    # SIGTERM as an exit: the copy is removed and the running test run killed on the way out
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))

    spans = []
    for part in filter(None, args.lines.split(",")):
        a, _, b = part.partition("-")
        spans.append((int(a), int(b or a)))
    targets = []
    for t in args.target:
        file, sep, tests = t.partition("::")
        file = file.strip()
        if not sep or not tests.strip():
            p.error(f"--target {t!r}: expected 'FILE :: PYTEST ARGS'")
        if not (ROOT / file).is_file():
            p.error(f"--target {t!r}: no file {file} in {ROOT.name}; fix the module list")
        targets.append((file, shlex.split(tests)))

    known = load_equivalent()
    again = None
    if args.rerun:
        earlier = json.loads(Path(args.rerun).read_text())
        again = {Mutant(**{k: d[k] for k in KEY_FIELDS}).key for d in earlier
                 if d["outcome"] in ("survived", "equivalent")}  # fmt: skip
    all_results, summary = [], []
    with tempfile.TemporaryDirectory(prefix="nvs-mutation-") as tmp:
        copy = Path(tmp)
        env = None
        if not args.list:
            shim = make_copy(copy)
            env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(shim), env.get("PYTHONPATH")]))
            probe = subprocess.run(
                [sys.executable, "-c", "import nvsbench.bench as b; print(b.__file__)"],
                cwd=copy, env=env, capture_output=True, text=True,
            )  # fmt: skip
            if not probe.stdout.strip().startswith(str(copy)):
                print(f"mutation: the copy does not import as nvsbench: {probe.stdout}")
                print(probe.stderr)
                return 2
            fork = hasattr(os, "fork") and not args.no_fork
            if fork:
                os.environ.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
                preload()
        for file, tests in targets:
            mutants = [m for m in mutants_of(ROOT / file, file) if _in_lines(m, spans)]
            chosen = sample(mutants, args.max, args.seed)
            if again is not None:
                chosen = [m for m in chosen if m.key in again]
            capped = f" (a sample of {len(chosen)})" if len(chosen) < len(mutants) else ""
            if again is not None:
                capped = f" ({len(chosen)} that survived in {Path(args.rerun).name})"
            print(f"== {file}: {len(mutants)} mutants{capped}; tests: {shlex.join(tests)}")
            if args.list:
                for m in chosen:
                    print(f"  {m.path}:{m.line}: {m.change:16} {m.source_line}")
                continue
            target = copy / file
            original = target.read_text()
            outcome, base_s = run_tests(copy, env, tests, 1800, fork)
            if outcome != "survived":
                print(f"  the tests fail (or hang) on the real code: {outcome}; skipped")
                summary.append((file, len(chosen), None, None, None, base_s))
                continue
            timeout = 3 * base_s + 30
            print(f"  baseline {base_s:.1f} s; timeout per mutant {timeout:.0f} s", flush=True)
            t0 = time.monotonic()
            try:
                for i, m in enumerate(chosen, 1):
                    target.write_text(m.mutated)
                    m.outcome, m.seconds = run_tests(copy, env, tests, timeout, fork)
                    if m.outcome == "survived" and m.key in known:
                        m.outcome = "equivalent"
                    d = asdict(m)
                    d.pop("mutated")
                    all_results.append(d)
                    if args.out:  # after every mutant: an interrupted run keeps what it did
                        Path(args.out).write_text(json.dumps(all_results, indent=1))
                    if m.outcome in ("survived", "equivalent"):
                        note = f"  # {known[m.key]}" if m.outcome == "equivalent" else ""
                        print(f"  [{i}/{len(chosen)}] {m.outcome.upper()} "
                              f"{m.path}:{m.line}: {m.change}  in  {m.source_line}{note}",
                              flush=True)  # fmt: skip
            finally:
                target.write_text(original)
            n_killed = sum(m.outcome in ("killed", "timeout") for m in chosen)
            n_equiv = sum(m.outcome == "equivalent" for m in chosen)
            n_surv = sum(m.outcome == "survived" for m in chosen)
            summary.append((file, len(chosen), n_killed, n_equiv, n_surv, time.monotonic() - t0))

    if not args.list:
        print("\nmodule                                        mutants  killed  equiv  survived"
              "  kill rate (of non-equivalent)   time")  # fmt: skip
        for file, n, k, e, s, secs in summary:
            if k is None:
                print(f"{file:45} {n:7}  tests fail on the real code")
                continue
            rate = 100.0 * k / (n - e) if n > e else 100.0
            print(f"{file:45} {n:7} {k:7} {e:6} {s:9}  {rate:6.1f} %{'':22} {secs:5.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
