"""``otas-logs tune`` on the command line: one-line errors, the printed (tokened) URL, a clean stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import urllib.error
import urllib.parse
import urllib.request

import pytest

from otas_logs.cli import main
from tests.jobs._mcap import RANDOM


@pytest.fixture(scope="module")
def random_annotated(sample_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_cli") / "run.otas.mcap"
    assert main(["annotate", str(sample_bag), "-o", str(out), *RANDOM, "--max-frames", "3"]) == 0
    return out


def test_bad_inputs_are_one_line_errors(sample_bag, oracle_annotated, tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap")
    annotated = oracle_annotated[0]
    cases = [
        ([str(sample_bag)], 1, "no /otas/tokens topic"),
        ([str(junk)], 1, "junk.mcap"),
        ([str(tmp_path / "missing.mcap")], 2, "log not found"),
        ([str(annotated), "-o", str(annotated)], 2, "would overwrite the input log"),
    ]
    for args, code, message in cases:
        assert main(["tune", *args]) == code, args
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and message in err, err


@pytest.mark.parametrize(
    ("signum", "code", "last_line"),
    [(signal.SIGINT, 0, "stopped"), (signal.SIGTERM, 143, "error: terminated by SIGTERM")],
)
def test_the_server_prints_its_url_and_stops_cleanly(random_annotated, tmp_path, signum, code, last_line):
    out = tmp_path / "chosen.toml"
    command = [
        sys.executable,
        "-m",
        "otas_logs",
        "tune",
        str(random_annotated),
        "--frames",
        "2",
        "-o",
        str(out),
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        lines = [proc.stdout.readline() for _ in range(2)]
        assert lines[1].startswith("open http://127.0.0.1:"), lines
        url = urllib.parse.urlsplit(lines[1].split()[1])
        token = urllib.parse.parse_qs(url.query)["token"][0]
        assert url.path == "/" and len(token) >= 32, lines
        api = f"http://{url.netloc}/api/info"
        with pytest.raises(urllib.error.HTTPError) as refused:  # the printed token is the way in
            urllib.request.urlopen(api, timeout=30)
        assert refused.value.code == 403
        refused.value.close()
        with urllib.request.urlopen(f"{api}?token={token}", timeout=30) as response:
            info = json.load(response)
        assert len(info["frames"]) == 2 and info["out"] == str(out) and not info["refine"]
        assert "annotated without a SAM 2.1 refiner" in info["refine_unavailable"]
        assert info["warning"].startswith("RANDOM WEIGHTS")  # the log was annotated with random weights
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] == last_line and "Traceback" not in err
    assert not out.exists()


def test_help_imports_neither_flask_nor_torch():
    code = (
        "import sys\nfrom otas_logs.cli import main\nmain(['tune', '--help'])\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('flask', 'werkzeug', 'torch')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "127.0.0.1" in out.stdout and out.stdout.splitlines()[-1] == "[]"
