"""End to end: the real `mavsdk` package's ftp and shell plugins against a real `sitl run`
subprocess on loopback (docs/ftp_shell.md): one run lists the state dir and asks the shell for a
parameter, as a MAVSDK user does against PX4 SITL."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk_e2e_support import Drone, Sitl, free_udp_ports, in_thread  # noqa: E402


@pytest.mark.timeout(120)
def test_mavsdk_ftp_list_and_shell_command(tmp_path: Path) -> None:
    from mavsdk.plugins.ftp import Ftp
    from mavsdk.plugins.shell import Device, Shell

    state = tmp_path / "state"
    (state / "log").mkdir(parents=True)
    (state / "notes.txt").write_text("hello\n")
    blob = bytes((i * 7919) & 0xFF for i in range(20_000))  # ~84 burst packets
    (state / "log" / "blob.bin").write_bytes(blob)
    gcs, api = free_udp_ports(2)
    sitl = Sitl(api_port=api, gcs_port=gcs, log_dir=tmp_path / "log", state_dir=state, speed=1.0).start()
    drone = None
    try:
        drone = Drone(api, sitl)
        ftp = Ftp(drone.system)
        shell = Shell(drone.system)
        drone._plugins.update(ftp=ftp, shell=shell)

        listing = in_thread(ftp.list_directory, "/", timeout_s=20, what="ftp.list_directory")
        entries = {(e.name, int(e.entry_type), e.size_bytes) for e in listing.entries}
        assert entries == {("log", 2, 0), ("notes.txt", 1, 6)}  # 2 DIRECTORY, 1 FILE

        results: list[str] = []
        downloaded = threading.Event()

        def on_progress(result, _progress, _user):
            results.append(result.name)
            if result.name != "NEXT":
                downloaded.set()

        (tmp_path / "got").mkdir()
        ftp.download_async("/log/blob.bin", str(tmp_path / "got"), True, on_progress)  # burst
        assert downloaded.wait(20) and results[-1] == "SUCCESS", results
        assert (tmp_path / "got" / "blob.bin").read_bytes() == blob
        # MAVSDK compares its own CRC32 with CalcFileCRC32's: the same variant as PX4's
        same = in_thread(ftp.are_files_identical, str(tmp_path / "got" / "blob.bin"), "/log/blob.bin")
        assert same is True
        (tmp_path / "other.bin").write_bytes(blob[:-1] + b"x")
        assert in_thread(ftp.are_files_identical, str(tmp_path / "other.bin"), "/log/blob.bin") is False

        got: list[str] = []
        answered = threading.Event()

        def on_receive(data, _user):
            got.append(data.data)
            if "MPC_XY_VEL_MAX [" in "".join(got) and "".join(got).rstrip().endswith("nsh>"):
                answered.set()

        shell.subscribe_receive(on_receive)
        in_thread(shell.send, "param show MPC_XY_VEL_MAX\n", Device.SHELL, what="shell.send")
        assert answered.wait(20), "".join(got)
        text = "".join(got)
        assert "x   MPC_XY_VEL_MAX [" in text and ": 12.0000" in text
    finally:
        if drone is not None:
            drone.close()
        sitl.stop()
