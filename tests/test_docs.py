"""Every fenced block of the README, docs/ and the pool cards, run or checked as a user
would paste it, so the documentation cannot drift from the code.

- ```python blocks run as scripts; ```c blocks are compiled (their header exported with the
  `star export` command the block names in a comment) and run;
- ```bash blocks: every `star`, `star-bench`, `python -m star...` and `python script.py`
  command is parsed by its own argument parser (its flags, choices and typed values
  checked); the quick ones (`star pools`, `info`, `plot-task-space`, `plot-pool`,
  `export`, `example`) also run unless they hold a placeholder (path/to/, DIR); the build and CI
  tools (pip, pytest, ruff, ...) are the ones .ci/run runs;
- plain ``` blocks are text (layouts, synopses); a `star` synopsis line among them names
  only options its subcommand has.
"""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    *sorted((ROOT / "models").glob("**/MODEL.md")),
]
# Tools .ci/run itself runs (or the README's development set-up); not star's to check.
TOOLS = {"pip", "pytest", "ruff", "mypy", "cmake", "ctest", "bash", "lint-imports", "pre-commit"}
TOOLS |= {"ray"}  # Ray's own command line (`ray start`), of the optional extra: not star's
QUICK = {"pools", "info", "plot-task-space", "plot-pool", "export", "example"}
# A word the reader replaces with their own (path/to/arm.xml, DIR, POOL, <pool>): such a
# command is parsed, not run.
PLACEHOLDER = re.compile(r"path/to/|^[A-Z_]+$|<[a-z]+>")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int  # of the opening fence, 1-based
    lang: str
    text: str

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def fenced_blocks(path: Path) -> list[Block]:
    blocks, lang, start, body = [], None, 0, []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("```"):
            if lang is None:
                lang, start, body = line[3:].strip(), n, []
            else:
                blocks.append(Block(path, start, lang, "\n".join(body) + "\n"))
                lang = None
        elif lang is not None:
            body.append(line)
    assert lang is None, f"{path}: a fenced block opened at line {start} is never closed"
    return blocks


BLOCKS = [b for p in DOCS for b in fenced_blocks(p)]


def _ids(blocks: list[Block]) -> list[str]:
    return [b.where for b in blocks]


def of(lang: str) -> list[Block]:
    return [b for b in BLOCKS if b.lang == lang]


def test_blocks_are_found_and_their_languages_known():
    assert len(BLOCKS) > 20 and of("python") and of("c") and of("bash")
    unknown = [b.where for b in BLOCKS if b.lang not in {"", "python", "c", "bash"}]
    assert not unknown, f"blocks in a language this test does not run: {unknown}"


@pytest.mark.parametrize("block", of("python"), ids=_ids(of("python")))
def test_python_block_runs(block, tmp_path):
    script = tmp_path / "block.py"
    script.write_text(block.text)
    r = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, f"{block.where} failed:\n{r.stderr[-3000:]}"


@pytest.mark.parametrize("block", of("c"), ids=_ids(of("c")))
def test_c_block_compiles_and_runs(block, tmp_path, monkeypatch):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    from star.cli import main

    monkeypatch.chdir(tmp_path)
    exports = re.findall(r"(star export [^*\n]*--header \S+)", block.text)
    assert exports, f"{block.where}: name the `star export ... --header H` that makes the header"
    for cmd in exports:
        assert main(shlex.split(cmd)[1:]) == 0, f"{block.where}: {cmd}"
    (tmp_path / "app.c").write_text(block.text)
    build = [cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "app.c", "-o", "app", "-lm"]
    r = subprocess.run(build, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, f"{block.where} does not compile:\n{r.stderr[-3000:]}"
    r = subprocess.run(["./app"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"{block.where}: the program exits with {r.returncode}\n{r.stderr}"


def shell_commands(text: str) -> list[list[str]]:
    """The commands of a bash block: continuations joined, comments dropped, `&&` split."""
    joined = re.sub(r"\\\n\s*", " ", text)
    cmds = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        while words:
            cut = words.index("&&") if "&&" in words else len(words)
            cmds.append(words[:cut])
            words = words[cut + 1 :]
    return [c for c in cmds if c]


def _parser(words: list[str]) -> tuple[argparse.ArgumentParser | None, list[str]]:
    """The argument parser a command line goes to and its arguments (None: a script)."""
    from star.cli import build_parser
    from star.paper import bench
    from star.paper.baselines import training

    if words[0] == "star":
        return build_parser(), words[1:]
    if words[0] == "star-bench" or words[:3] == ["python", "-m", "star.paper.bench"]:
        return bench.build_parser(), words[1:] if words[0] == "star-bench" else words[3:]
    if words[:2] == ["python", "-m"] and words[2] in {"star.baselines", "star.paper.baselines"}:
        return training.build_parser(), words[3:]
    if words[:2] == ["python", "-m"] and words[2] == "star":
        return build_parser(), words[3:]
    return None, words


def _parses(parser: argparse.ArgumentParser, argv: list[str]) -> str:
    """'' when argv parses, else argparse's complaint."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            parser.parse_args(argv)
        except SystemExit as exc:
            return err.getvalue().strip() or f"exit {exc.code}"
    return ""


# argparse accepts a script's argv then stops: the script's own parser checks them.
_PARSE_ONLY = """
import argparse, runpy, sys
def _stop(self, args=None, namespace=None):
    argparse.ArgumentParser._real(self, args, namespace)
    raise SystemExit(0)
argparse.ArgumentParser._real = argparse.ArgumentParser.parse_args
argparse.ArgumentParser.parse_args = _stop
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def _check_script(block: Block, words: list[str]) -> str:
    script = ROOT / words[1]
    if not script.is_file():
        return f"{words[1]}: no such script"
    r = subprocess.run(
        [sys.executable, "-c", _PARSE_ONLY, str(script), *words[2:]],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return "" if r.returncode == 0 else r.stderr.strip()[-1000:]


@pytest.mark.parametrize("block", of("bash"), ids=_ids(of("bash")))
def test_bash_block_commands_parse(block, tmp_path, monkeypatch):
    from star.cli import main

    monkeypatch.chdir(tmp_path)
    for words in shell_commands(block.text):
        parser, argv = _parser(words)
        if parser is None and words[0] == "python" and words[1].endswith(".py"):
            problem = _check_script(block, words)
        elif parser is None:
            assert words[0] in TOOLS, f"{block.where}: `{shlex.join(words)}`: an unknown command"
            continue
        else:
            problem = _parses(parser, argv)
        assert not problem, f"{block.where}: `{shlex.join(words)}`:\n{problem}"
        placeholder = any(PLACEHOLDER.search(w) for w in argv)
        if words[0] == "star" and argv and argv[0] in QUICK and not placeholder:
            assert main(argv) == 0, f"{block.where}: `{shlex.join(words)}` failed"


def _options(parser: argparse.ArgumentParser, command: str) -> set[str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert command in sub.choices, f"star {command}: no such command"
    return {o for a in sub.choices[command]._actions for o in a.option_strings}


def test_text_synopses_name_real_options():
    from star.cli import build_parser

    parser = build_parser()
    for block in of(""):
        for line in re.sub(r"\n\s+(?=\[|--)", " ", block.text).splitlines():
            m = re.match(r"\s*star ([a-z-]+)\b(.*)", line)
            if not m:
                continue
            known = _options(parser, m.group(1))
            named = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", m.group(2)))
            assert named <= known, f"{block.where}: star {m.group(1)}: {named - known}"


def test_the_checks_catch_drift():
    from star.cli import build_parser

    assert shell_commands("a x \\\n  --y 1 && b # c\n") == [["a", "x", "--y", "1"], ["b"]]
    assert "unrecognized" in _parses(build_parser(), ["pools", "--no-such-flag"])
    assert _parses(build_parser(), ["pools"]) == ""
    bad = Block(ROOT / "README.md", 1, "bash", "python experiments/scripts/none.py\n")
    assert "no such script" in _check_script(bad, ["python", "experiments/scripts/none.py"])
    stale = ["python", "experiments/scripts/ppo_late_phase.py", "--no-such-flag"]
    assert "unrecognized" in _check_script(bad, stale)
