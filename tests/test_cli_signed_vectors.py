"""Vector options whose value starts with a minus sign (a backward push, a push direction
to the right) parse without an equals sign."""

import pytest

from tune.cli import build_parser, main
from tune.cli._args import parse_push


def _parse(argv):
    from tune.cli import _join_signed_vectors

    return build_parser().parse_args(_join_signed_vectors(argv))


def test_a_backward_push_parses_as_written():
    args = _parse(["walk", "--push", "-60,0,0@4.9:0.2", "--push", "0,-40.5,0@5:0.2",
                   "--push=-1,0,0@6:0.1", "--velocity", "-0.2"])
    assert [tuple(parse_push(p).force) for p in args.push] == [
        (-60.0, 0.0, 0.0), (0.0, -40.5, 0.0), (-1.0, 0.0, 0.0)]
    assert args.velocity == pytest.approx(-0.2)


def test_a_push_direction_to_the_right_parses_as_written():
    assert _parse(["plan", "--push-capacity", "5", "--push-direction", "-1,0"]).push_direction \
        == "-1,0"
    assert _parse(["plan", "--push-direction", ".5,-1"]).push_direction == ".5,-1"


def test_an_option_after_push_is_still_an_option(capsys):
    # "--push --json": the push's value is missing, argparse says so (exit 2)
    with pytest.raises(SystemExit) as e:
        main(["walk", "--push", "--json"])
    assert e.value.code == 2
    assert "--push" in capsys.readouterr().err


def test_a_bad_backward_push_is_named_by_the_walk_command(tmp_path, capsys):
    out = tmp_path / "walk"
    assert main(["walk", "--push", "-60,0,0@-1:0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "-60,0,0@-1:0.2" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
