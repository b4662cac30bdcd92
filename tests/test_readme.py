"""The README's commands and snippets do what it says: every ``robustwalk`` command it
shows parses with the real parser (the table's placeholders filled in), and its Python
snippets run as written."""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

import tune.cli

README = Path(__file__).resolve().parent.parent / "README.md"
TEXT = README.read_text()

#: Placeholder of the command table → a value of that kind.
PLACEHOLDERS = {
    "DIR": "runs/x", "RUN_DIR": "runs/x", "SCENARIO": "s2-nominal", "S": "1", "N": "2",
    "K": "1", "B": "70", "G": "30", "V": "0.5", "W": "1e4", "M": "0.03", "P": "0.2",
    "A": "0.2", "ADDR": "local", "NAME": "mpc", "MU": "0.5", "KP,KD": "500,10",
}


def _fenced(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", TEXT, flags=re.S)


def _code_commands() -> list[str]:
    """Every ``robustwalk ...`` line of the README's plain code blocks, verbatim."""
    out = []
    for block in _fenced(""):
        for line in block.splitlines():
            line = line.split("#")[0].strip()
            cmd = line.split("&&")[-1].strip()
            cmd = re.sub(r"^\S*/robustwalk", "robustwalk", cmd)
            if cmd.startswith("robustwalk "):
                out.append(cmd)
    return out


def _fill(template: str) -> str:
    """A table row's command with each ``A|B`` alternative its first, optional groups
    kept and placeholders replaced."""
    s = template.replace("\\|", "|")
    # A bracket of prose (``[walk's options]``) stands for options shown elsewhere.
    s = re.sub(r"\[(?!-)[^\[\]]*\]", " ", s)
    # [--a X | --b Y] keeps the first; then a|b|c keeps a.
    s = re.sub(r"\[([^\[\]]*?)\s\|\s[^\[\]]*\]", r"[\1]", s)
    s = re.sub(r"(\S+?)(?:\|[^\s\]]+)+", r"\1", s)
    s = s.replace("[", " ").replace("]", " ").replace("...", " ")
    words = [PLACEHOLDERS.get(w, w) for w in s.split()]
    # ``--to seed:N``: the placeholder inside a word.
    words = [re.sub(r":N$", ":2", w) for w in words]
    return " ".join(words)


def _table_commands() -> list[str]:
    section = TEXT.split("## Commands", 1)[1].split("\n## ", 1)[0]
    return [_fill(m) for m in re.findall(r"^\| `(robustwalk [^`]+)` \|", section, flags=re.M)]


def _parses(cmd: str) -> None:
    argv = shlex.split(cmd)[1:]
    with contextlib.redirect_stderr(io.StringIO()) as err:
        try:
            args = tune.cli.build_parser().parse_args(argv)
        except SystemExit:
            pytest.fail(f"README command does not parse: {cmd}\n{err.getvalue()}")
    assert callable(args.func)


def test_the_readme_shows_every_command():
    commands = {shlex.split(c)[1] for c in _table_commands()}
    assert commands == set(tune.cli.COMMANDS)


@pytest.mark.parametrize("cmd", _code_commands() + _table_commands())
def test_every_readme_command_parses(cmd):
    _parses(cmd)


def test_every_bench_of_the_readme_exists():
    row = next(c for c in _table_commands() if c.startswith("robustwalk bench"))
    assert row.split()[2] in tune.cli.BENCHES
    listed = re.search(r"`robustwalk bench ([a-z\\|]+) ", TEXT).group(1).split("\\|")
    assert set(listed) == set(tune.cli.BENCHES)


def _snippet(marker: str) -> str:
    block = TEXT.split(f"<!-- {marker} -->", 1)[1]
    return re.search(r"```python\n(.*?)```", block, flags=re.S).group(1)


def test_the_optimize_snippet_runs_as_written_and_leaves_nothing(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where out=None would write
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_snippet("optimize-snippet"), "README.md", "exec"), {})
    printed = out.getvalue().split()
    assert printed[0] == "Weights" and float(printed[1]) >= 0
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_python_snippet_steps_in_place(capsys):
    exec(compile(_snippet("python-snippet"), "README.md", "exec"), {})
    assert capsys.readouterr().out.strip() == "False"


def _walk_row() -> str:
    """The table's ``walk`` command as written, without its optional ``[...]`` options."""
    section = TEXT.split("## Commands", 1)[1].split("\n## ", 1)[0]
    row = re.search(r"^\| `(robustwalk walk [^`]+)` \|", section, flags=re.M).group(1)
    return row.split(" [", 1)[0]


@pytest.mark.slow
@pytest.mark.parametrize("which", ["documented", "plain"])
def test_the_readmes_walks_walk(tmp_path, capsys, which):
    # The README says both walk the 10 s (they fell within 1.5 s when the example pushed
    # with 60 N on μ = 0.15 and the plain walk planned β = γ = 0).
    import json

    cmd = _walk_row() if which == "documented" else "robustwalk walk --out DIR"
    argv = [*shlex.split(cmd.replace("DIR", str(tmp_path / "w")))[1:], "--json"]
    assert tune.cli.main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert not summary["fell"], summary
    assert summary["duration"] == pytest.approx(10.0, abs=0.01)
