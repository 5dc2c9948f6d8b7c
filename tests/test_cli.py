import subprocess
import sys

from replay.cli import main


def test_no_command_is_exit_2(capsys):
    assert main([]) == 2


def test_unknown_option_is_one_line_exit_2():
    proc = subprocess.run([sys.executable, "-m", "replay.cli", "--bogus"], capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("vegetrack ")
