"""The CLI's exit codes and one-line messages for usage errors (typer 0.29 carries its own click)."""

from __future__ import annotations

import pytest

from vtbench.cli.main import main


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["eval", "--no-such-option"], "No such option: --no-such-option"),
        (["frobnicate"], "No such command 'frobnicate'"),
        (["eval"], "Missing argument"),
        (["sim", "--seed", "abc"], "Invalid value for '--seed'"),
        (["eval", "x", "--runs", "abc"], "Invalid value for '--runs'"),
        (["eval", "x", "--runs", "1000000000"], "less than or equal to 1000"),
        (["tune", "x", "--out", "c.toml", "--runs", "5000"], "Invalid value for '--runs'"),
    ],
)
def test_usage_error_is_exit_2_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(argv)
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if ln.strip()]
    assert code == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith("vtbench: error: vtbench")
    assert needle in lines[0]
    assert "internal error" not in lines[0] and "Traceback" not in lines[0]


def test_info_refuses_a_bad_setting_before_any_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--set", "tactile.n_particles=abc"]) == 2
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if ln.strip()]
    assert lines == ["vtbench: error: --set tactile.n_particles=abc: tactile.n_particles must be an integer, got 'abc'"]


def test_bare_command_prints_help_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    out = capsys.readouterr()
    assert "Usage: vtbench" in out.out
    assert "internal error" not in out.err


def test_version_and_help_exit_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert main(["eval", "--help"]) == 0
    out = capsys.readouterr()
    assert "vtbench" in out.out and "Usage: vtbench eval" in out.out


def test_typer_is_the_pinned_series() -> None:
    """main.py catches ``typer.TyperException``: a typer outside 0.29.x must be re-checked."""
    import typer

    assert typer.__version__.startswith("0.29.")


@pytest.mark.parametrize("value", ["", " ", ",", " , "])
def test_an_empty_estimator_list_is_refused(value: str, tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """`-e ""` (an unset shell variable, say) ran the default estimators without a word; it is
    refused in one line, before any trial is read, as `sweep -e ""` is."""
    from trialfactory import make_trial

    want = (f"vtbench: error: --estimators {value!r} names no estimator; give a comma list of vision, tactile,"
            " fusion, fusion-adaptive, fusion-smoothed, vision-detect, 'default' or 'all'")
    assert main(["eval", str(tmp_path / "no-such-trial"), "-e", value]) == 2
    out = capsys.readouterr()
    assert [ln for ln in (out.out + out.err).splitlines() if ln.strip()] == [want]
    trial = make_trial(tmp_path / "t")
    assert main(["sweep", str(trial), "-p", "tactile.n_particles=100", "-o", str(tmp_path / "sw"), "-e", value]) == 2
    out = capsys.readouterr()
    assert [ln for ln in (out.out + out.err).splitlines() if ln.strip()] == [want]
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize(("value", "example"), [
    ("default,vision-detect", "vision,tactile,fusion,fusion-adaptive,fusion-smoothed,vision-detect (that is -e all)"),
    ("default,vision", "vision,tactile,fusion,fusion-adaptive,fusion-smoothed (that is -e default)"),
    ("vision-detect, all", "vision,tactile,fusion,fusion-adaptive,fusion-smoothed,vision-detect (that is -e all)"),
])
def test_default_or_all_in_a_list_is_refused_with_the_list_to_give(value: str, example: str, tmp_path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """`-e default,vision-detect` was refused as "unknown estimator(s) ['default']", though 'default'
    is a word -e takes: the line says they stand alone and gives the list meant."""
    assert main(["eval", str(tmp_path / "no-such-trial"), "-e", value]) == 2
    out = capsys.readouterr()
    assert [ln for ln in (out.out + out.err).splitlines() if ln.strip()] == [
        f"vtbench: error: --estimators {value!r}: 'default' and 'all' stand alone, never in a list ('default':"
        " vision, tactile, fusion, fusion-adaptive, fusion-smoothed; 'all': every registered estimator); to add"
        f" estimators list them all, e.g. -e {example}"]
    assert main(["eval", str(tmp_path / "no-such-trial"), "-e", "default,nope"]) == 2  # an unknown name first
    assert "unknown estimator(s) ['nope']" in capsys.readouterr().err
