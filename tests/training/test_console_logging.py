"""The trainers' console: quiet stays quiet after train.log is attached.

Run in a fresh interpreter: under pytest the root logger has handlers, and ``console_logging``
then (rightly) leaves the console to them."""

import subprocess
import sys

SCRIPT = """
import logging, pathlib, sys
from torch_awft.training.common import attach_log_file, console_logging
log = logging.getLogger("torch_awft.console_check")
console_logging(log, quiet=sys.argv[1] == "quiet")
attach_log_file(log, pathlib.Path(sys.argv[2]))
log.info("progress line")
log.warning("a warning")
"""


def _run(mode, folder):
    return subprocess.run([sys.executable, "-c", SCRIPT, mode, str(folder)],
                          capture_output=True, text=True, check=True).stdout


def test_quiet_console_survives_the_log_file(tmp_path):
    out = _run("quiet", tmp_path)
    assert "progress line" not in out and "a warning" in out
    text = (tmp_path / "train.log").read_text()
    assert "progress line" in text and "a warning" in text


def test_loud_console_prints_info(tmp_path):
    out = _run("loud", tmp_path)
    assert "progress line" in out and "a warning" in out
