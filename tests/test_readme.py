"""The commands of README.md run, so that the manual cannot drift from the code.

The fenced code blocks of README.md are read and checked as follows.

- Shell blocks (``sh``, ``bash``, ``console``, ``shell``): a line is split into
  commands at ``&&``, ``||``, ``;`` and ``|``.  Every command whose program is
  named ``sph-*`` (also as ``.venv/bin/sph-*``) must be a console script that
  vdwsph installs, and is run in-process in a folder that holds a copy of
  ``examples/`` and a short run of the quench (``quench.h5``,
  ``quench.checkpoint.h5``):

  - its ``--help`` must exit 0 and list every option the line uses;
  - if that help offers ``--dry-run``, the line runs with ``--dry-run`` added
    (the scene is checked and one evaluation timed, nothing is written);
  - otherwise the line runs as written, so such README examples must take
    seconds on the short run (``sph-plot``, ``sph-figures`` do);
  - it must exit 0, or with N when its comment says ``exits with N`` (for
    examples of refused input).

  A new ``sph-*`` entry point (``[project.scripts]``) and its README section
  are covered by these rules without a change here.  ``python examples/X.py
  ARGS`` runs the example (in-process) with ``SHORT_STEPS`` as its only argument (an
  example script takes the number of steps to run as its first argument).
  The test command must be ``.venv/bin/python -m pytest -q``, the one that
  ``.ci/run`` runs.  Other commands (``apt-get``, ``pip``) are not run.
- ``python`` blocks are executed in that folder, in order, with every stage
  of a scene read by ``vdwsph.scene.load_scene`` cut to ``SHORT_STEPS`` steps.
- ``toml`` blocks must be valid scenes, and run with ``sph-run --dry-run``.

Every bundled scene must be listed in the README and run with ``--dry-run``,
and every relative link of the README, CHANGES.md and docs/*.md must name an
existing file (and, for a Markdown file, an existing heading).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import os
import re
import runpy
import shlex
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import vdwsph.scene
from vdwsph.scene import bundled_scenes

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHORT_STEPS = 10
TEST_COMMAND = ".venv/bin/python -m pytest -q"
SHELL = {"sh", "bash", "console", "shell"}
SEPARATORS = {"&&", "||", ";", "|"}


# ------------------------------------------------------------------ reading the README


def code_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block, in order."""
    return [(m.group(1).strip().lower(), m.group(2))
            for m in re.finditer(r"^```([^\n`]*)\n(.*?)^```\s*$", text, re.M | re.S)]


def shell_lines(body: str) -> list[str]:
    """Logical lines of a shell block: continuations joined, prompts and blanks dropped."""
    lines, held = [], ""
    for raw in body.splitlines():
        line = held + raw.strip()
        if line.endswith("\\"):
            held = line[:-1] + " "
            continue
        held = ""
        line = line.removeprefix("$ ")
        if line and not line.startswith("#"):
            lines.append(line)
    return lines


def commands(line: str) -> list[list[str]]:
    """The commands of one shell line (words each), split at the separators."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    lexer.commenters = "#"
    out: list[list[str]] = [[]]
    for word in lexer:
        if word in SEPARATORS:
            out.append([])
        else:
            out[-1].append(word)
    return [c for c in out if c]


def readme() -> str:
    return README.read_text(encoding="utf-8")


def blocks_of(*languages: str) -> list[str]:
    return [body for lang, body in code_blocks(readme()) if lang in languages]


def readme_commands() -> list[tuple[str, list[str]]]:
    """(line, words) of every command in the README's shell blocks."""
    return [(line, words) for body in blocks_of(*SHELL) for line in shell_lines(body)
            for words in commands(line)]


def entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    """The ``sph-*`` console scripts installed by vdwsph."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group="console_scripts")
            if ep.name.startswith("sph-") and ep.dist is not None and ep.dist.name == "vdwsph"}


def sph_commands() -> list[tuple[str, list[str]]]:
    return [(line, words) for line, words in readme_commands()
            if Path(words[0]).name.startswith("sph-")]


def _id(item: tuple[str, list[str]]) -> str:
    return " ".join(Path(item[1][0]).name.split() + item[1][1:])


# ------------------------------------------------------------------ running


@contextlib.contextmanager
def working_directory(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def call(program: str, args: list[str]) -> tuple[int, str]:
    """Run console script ``program`` in-process with ``args``: (exit status, output)."""
    func = entry_points()[program].load()
    buffer = io.StringIO()
    old_argv = sys.argv
    sys.argv = [program, *args]
    try:
        with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
            try:
                status = func()
            except SystemExit as exc:  # argparse: --help, usage errors
                status = exc.code
    finally:
        sys.argv = old_argv
    if status is None:
        status = 0
    return (status if isinstance(status, int) else 1), buffer.getvalue()


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``examples/`` and a short quench: run file, checkpoint, XDMF."""
    folder = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "examples", folder / "examples")
    with working_directory(folder):
        status, out = call("sph-run", [
            "quench", "-q", "--set", f"stage.1.steps={SHORT_STEPS}",
            "--set", f"stage.2.steps={2 * SHORT_STEPS}",
            "--set", f"output.frame_every={SHORT_STEPS}",
            "--set", f"output.checkpoint_every={SHORT_STEPS}"])
    assert status == 0, out
    for name in ("quench.h5", "quench.checkpoint.h5", "quench.xdmf"):  # as the README says
        assert (folder / name).is_file(), f"the run wrote no {name}"
    return folder


# ------------------------------------------------------------------ the checks


def test_readme_has_the_commands_this_test_checks() -> None:
    programs = {Path(words[0]).name for _, words in sph_commands()}
    assert {"sph-run", "sph-plot", "sph-figures"} <= programs
    assert blocks_of("python") and blocks_of("toml")


def test_quick_start_is_two_commands_and_the_ci_test_command() -> None:
    """The quick start: one line that installs and runs the quench, one that runs the tests."""
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", readme(), re.M | re.S)
    assert section, "README.md has no '## Quick start' section"
    lines = [line for lang, body in code_blocks(section.group(1)) if lang in SHELL
             for line in shell_lines(body)]
    assert len(lines) == 2, f"the quick start has {len(lines)} command lines, not 2"
    run, test = (commands(line) for line in lines)
    assert [Path(run[-1][0]).name, *run[-1][1:]] == ["sph-run", "quench"]
    assert " ".join(test[-1]) == TEST_COMMAND
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert ci[-1] == TEST_COMMAND, ".ci/run no longer ends with the README's test command"


@pytest.mark.parametrize("item", sph_commands(), ids=_id)
def test_sph_command(item: tuple[str, list[str]], run_folder: Path) -> None:
    line, words = item
    program, args = Path(words[0]).name, words[1:]
    installed = entry_points()
    assert program in installed, f"README.md runs {program}, which vdwsph does not install " \
                                 f"(installed: {', '.join(sorted(installed))})"
    status, help_text = call(program, ["--help"])
    assert status == 0, help_text
    for word in args:
        if word.startswith("-"):
            option = word.split("=", 1)[0]
            assert re.search(rf"(^|[\s,\[]){re.escape(option)}\b", help_text), \
                f"{line!r}: {program} --help does not list {option}"
    if "--dry-run" in help_text and "--dry-run" not in args:
        args = [*args, "--dry-run"]
    expected = re.search(r"#.*\bexits with (\d+)\b", line)
    with working_directory(run_folder):
        status, out = call(program, args)
    assert status == (int(expected.group(1)) if expected else 0), \
        f"{line!r} exited with {status}:\n{out}"


@pytest.mark.parametrize("scene", bundled_scenes())
def test_bundled_scene_listed_and_dry_runs(scene: str, run_folder: Path) -> None:
    assert re.search(rf"^\| `{re.escape(scene)}` \|", readme(), re.M), \
        f"bundled scene {scene} is missing from the README's scene table"
    with working_directory(run_folder):
        status, out = call("sph-run", [scene, "--dry-run"])
    assert status == 0, out
    assert "estimate" in out


def test_toml_blocks_are_scenes(run_folder: Path) -> None:
    for k, body in enumerate(blocks_of("toml")):
        vdwsph.scene.parse_scene(body, source=f"README toml block {k + 1}")
        path = run_folder / f"readme_block_{k + 1}.toml"
        path.write_text(body, encoding="utf-8")
        with working_directory(run_folder):
            status, out = call("sph-run", [str(path), "--dry-run"])
        assert status == 0, out


def test_python_blocks_run(run_folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    full_load = vdwsph.scene.load_scene

    def short_load(path_or_name, overrides=()):
        stages = full_load(path_or_name, overrides).stages
        cut = [f"stage.{k}.steps={min(s.steps, SHORT_STEPS)}" for k, s in enumerate(stages, 1)]
        return full_load(path_or_name, [*overrides, *cut])

    monkeypatch.setattr(vdwsph.scene, "load_scene", short_load)
    for k, body in enumerate(blocks_of("python")):
        with working_directory(run_folder), contextlib.redirect_stdout(io.StringIO()):
            exec(compile(body, f"README python block {k + 1}", "exec"), {"__name__": "__readme__"})


def example_lines() -> list[list[str]]:
    return [words for _, words in readme_commands()
            if len(words) >= 2 and Path(words[0]).name.startswith("python")
            and words[1].startswith("examples/") and words[1].endswith(".py")]


@pytest.mark.parametrize("words", example_lines(), ids=lambda w: w[1])
def test_example_script_runs_shortened(words: list[str], run_folder: Path) -> None:
    script = ROOT / words[1]
    assert script.is_file(), f"README.md runs {words[1]}, which does not exist"
    old_argv = sys.argv
    sys.argv = [str(script), str(SHORT_STEPS)]
    try:
        with working_directory(run_folder), contextlib.redirect_stdout(io.StringIO()):
            runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        assert exc.code in (0, None), f"{words[1]} exited with {exc.code}"
    finally:
        sys.argv = old_argv


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def documents() -> list[Path]:
    """The user documentation whose links are checked."""
    return [README, ROOT / "CHANGES.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(doc: Path) -> None:
    text = re.sub(r"^```.*?^```", "", doc.read_text(encoding="utf-8"), flags=re.M | re.S)
    for link in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", link):
            continue
        target, _, anchor = link.partition("#")
        path = (doc.parent / target).resolve() if target else doc
        assert path.exists(), f"{doc.name} links to {target}, which does not exist"
        if anchor and path.suffix == ".md":
            headings = re.findall(r"^#+ (.+)$", path.read_text(encoding="utf-8"), re.M)
            assert anchor in {github_anchor(h) for h in headings}, \
                f"{doc.name} links to {link}: no such heading in {target}"
