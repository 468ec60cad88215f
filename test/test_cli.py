"""``./hopper simulate`` and ``./hopper stability`` as a user calls them (they start no ROS
graph): a given parameter file is read, and one that is not there is refused by name, not run
on the defaults."""

import subprocess
import sys

import pytest


def _hopper(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hopper_bringup.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("command", [["simulate", "--duration", "2"], ["stability"]])
def test_a_missing_parameter_file_is_refused_by_name(command, tmp_path):
    missing = tmp_path / "nope.yaml"
    out = _hopper(*command, "--params", str(missing))
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert f"hopper {command[0]}: error: --params {missing}: no such parameter file" in out.stderr
    assert out.stdout == ""  # nothing was computed


def test_a_given_parameter_file_is_the_model_simulated(tmp_path):
    default = _hopper("simulate", "--duration", "2")
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text("plant:\n  ros__parameters:\n    m_b: 12.0\n")
    other = _hopper("simulate", "--duration", "2", "--params", str(heavy))
    assert default.returncode == 0 and other.returncode == 0, (default.stderr, other.stderr)
    assert "energy ledger" in default.stdout and "energy ledger" in other.stdout
    assert other.stdout != default.stdout  # a heavier body hops otherwise


def test_a_closed_pipe_ends_the_command_quietly():
    """``./hopper simulate | head -2``: the reader goes away; the command ends with 141 (128 +
    SIGPIPE, as a shell says of a command that SIGPIPE ended), without a traceback. 600 s of
    hops are about 140 kB of table, more than the pipe holds: the command is still writing."""
    proc = subprocess.Popen([sys.executable, "-m", "hopper_bringup.cli", "simulate",
                             "--duration", "600"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        first = [proc.stdout.readline() for _ in range(2)]
        proc.stdout.close()  # as head does once it has its lines
        err = proc.stderr.read()
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert first[0].startswith("hopper simulate: taubar")
    assert proc.returncode == 141, err
    assert "Traceback" not in err, err


def test_ctrl_c_ends_a_command_with_130_and_says_so(monkeypatch, capfd):
    import hopper_bringup.cli as cli

    def interrupted(_args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_simulate", interrupted)
    assert cli.main(["simulate"]) == 130
    assert "hopper simulate: interrupted" in capfd.readouterr().err
