"""The ``record`` and ``emulate`` commands: device path first, Ctrl-C, a lost device,
bad input as one line with exit status 2."""

import argparse
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gesture_prims._cli import main
from gesture_prims.ingest import DEFAULT_ITEMS, FastrakEmulator, load_recording, parse_records
from gesture_prims.ingest._cli import add_commands, cmd_emulate, cmd_record

CLI = "import sys; from gesture_prims._cli import main; sys.exit(main())"


def _cli(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CLI, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def test_add_commands_wires_both_commands():
    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(
        ["record", "--port", "P", "--out", "D", "--binary", "--stations", "1,2", "--duration", "3"]
    )
    assert args.func is cmd_record and args.binary and args.duration == 3.0
    assert args.items == "2,11,1" and args.hemisphere is None
    args = parser.parse_args(
        [
            "emulate",
            "--rate",
            "60",
            "--silence-at",
            "1:2",
            "--silence-at",
            "5:1",
            "--vanish-at",
            "9",
        ]
    )
    assert args.func is cmd_emulate and args.silence_at == ["1:2", "5:1"]


@pytest.mark.unchecked
def test_emulate_prints_device_first_and_record_reads_it(tmp_path, capsys):
    emu = _cli("emulate", "--time-scale", "10", "--garbage-every", "5", "--truncate-every", "9")
    try:
        port = emu.stdout.readline().strip()
        assert port.startswith("/dev/")
        out = tmp_path / "rec"
        assert main(["record", "--port", port, "--duration", "1.5", "--out", str(out)]) == 0
        captured = capsys.readouterr()
        assert captured.out.strip() == str(out)
        assert "records/s" in captured.err and "stations 1:ok 2:ok 3:ok 4:ok" in captured.err
        rec = load_recording(out)
        assert len(rec.times) > 100 and rec.meta["stop_reason"] == "duration"
        assert rec.skipped_bytes > 0  # the faults were there
        # every 9th record was cut; the last frame may be cut by the end of the recording
        missing = np.isnan(rec.positions[:-1, :, 0]).sum()
        assert missing == rec.positions[:-1, :, 0].size // 9
    finally:
        emu.send_signal(signal.SIGTERM)
        _, err = emu.communicate(timeout=10)
    assert emu.returncode == 0, err
    assert "Traceback" not in err


@pytest.mark.unchecked
def test_record_ctrl_c_stops_cleanly(tmp_path):
    out = tmp_path / "rec"
    with FastrakEmulator(time_scale=5) as emu:
        proc = _cli("record", "--port", emu.port, "--out", str(out))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            raw = out / "raw.bin"
            if raw.exists() and raw.stat().st_size > 150 * 54:  # 150 records
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr and stdout.strip() == str(out)
    rec = load_recording(out)
    assert rec.meta["complete"] and rec.meta["stop_reason"] == "stopped"
    raw = (out / "raw.bin").read_bytes()
    assert rec.n_records == len(parse_records(raw, items=DEFAULT_ITEMS)) > 100


@pytest.mark.parametrize("mode", ["close", "mute"])
@pytest.mark.unchecked
def test_record_lost_device_exit_3_keeps_data(tmp_path, capsys, mode):
    out = tmp_path / "rec"
    with FastrakEmulator(time_scale=5, vanish_at=2.0, vanish_mode=mode) as emu:
        status = main(
            [
                "record",
                "--port",
                emu.port,
                "--out",
                str(out),
                "--watchdog",
                "0.2",
                "--give-up",
                "0.8",
            ]
        )
        sent = emu.complete_records()
    err = capsys.readouterr().err
    assert status == 3
    lines = [line for line in err.splitlines() if "device lost" in line]
    assert len(lines) == 1 and "Traceback" not in err
    rec = load_recording(out)
    assert rec.meta["stop_reason"] == "device_lost"
    assert rec.n_records == len(sent) == 4 * 60  # everything sent was kept


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["record", "--port", "/nonexistent/tty", "--out", "{tmp}/a"], "cannot open"),
        (["record", "--port", "P", "--stations", "1,9", "--out", "{tmp}/a"], "stations"),
        (["record", "--port", "P", "--stations", "x", "--out", "{tmp}/a"], "--stations"),
        (
            ["record", "--port", "P", "--stations", "1,1", "--out", "{tmp}/a"],
            "stations: expected distinct station numbers in 1..4, got [1, 1] (station 1 more "
            "than once)",
        ),
        (["record", "--port", "P", "--duration", "-1", "--out", "{tmp}/a"], "--duration"),
        (["record", "--port", "P", "--out", "{tmp}/a", "--watchdog", "5"], "give_up"),
        (["record", "--port", "P", "--items", "2,9", "--out", "{tmp}/a"], "items"),
        (["record", "--port", "P", "--hemisphere", "1,0", "--out", "{tmp}/a"], "--hemisphere"),
        (["emulate", "--silence-at", "x"], "--silence-at"),
        (["emulate", "--rate", "0"], "--rate"),
        (["emulate", "--stations", "1,2,2"], "distinct station numbers"),
        (["emulate", "--truncate-every", "1"], "truncate_every"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, expected):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and expected in err
    assert not (tmp_path / "a").exists()


@pytest.mark.unchecked
def test_record_items_and_hemisphere_reach_the_unit(tmp_path, capsys):
    out = tmp_path / "rec"
    with FastrakEmulator(time_scale=5) as emu:
        assert (
            main(
                [
                    "record",
                    "--port",
                    emu.port,
                    "--out",
                    str(out),
                    "--binary",
                    "--items",
                    "2,4,5,6,7,1",
                    "--hemisphere",
                    "0,0,1",
                    "--duration",
                    "1",
                ]
            )
            == 0
        )
        assert emu.items[3] == (2, 4, 5, 6, 7, 1) and list(emu.hemisphere[3]) == [0, 0, 1]
    rec = load_recording(out)
    assert rec.meta["output_items"] == [2, 4, 5, 6, 7, 1] and rec.meta["hemisphere"] == [0, 0, 1]
    assert rec.meta["record_length"] == 3 + 5 * 12 + 2 and rec.n_records > 40
    whole = ~np.isnan(rec.rotations).any(axis=(2, 3))
    np.testing.assert_allclose(
        rec.rotations[whole], np.linalg.inv(np.swapaxes(rec.rotations[whole], -1, -2)), atol=1e-9
    )
