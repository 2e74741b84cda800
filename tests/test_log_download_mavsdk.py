"""MAVSDK's log_files plugin against `sitl run` (docs/ulog.md §4), as the upstream
logfile_download example uses it: get_entries, then download_log_file, byte for byte; and
erase_all_log_files empties the list."""

from __future__ import annotations

import threading

import pytest

from mavsdk_e2e_support import Drone, E2EError, Sitl, free_udp_port, ok


@pytest.mark.timeout(120)
def test_mavsdk_lists_and_downloads_the_flight_log(tmp_path):
    sitl = Sitl(free_udp_port(), free_udp_port(), tmp_path / "logs", tmp_path / "state", speed=10).start()
    drone = None
    try:
        drone = Drone(sitl.api_port, sitl)
        drone.wait_healthy()
        t = drone.telemetry
        ok(drone.action.arm_async)  # a log is made from arming to disarming
        drone.wait(lambda: t.armed(), 5.0, "armed")
        ok(drone.action.disarm_async)
        drone.wait(lambda: not t.armed(), 5.0, "disarmed")
        (on_disk,) = (tmp_path / "state" / "log").glob("*/*.ulg")
        drone.wait(lambda: on_disk.stat().st_size > 1000, 5.0, "log closed")

        from mavsdk.plugins.log_files import LogFiles, LogFilesResult

        log_files = LogFiles(drone.system)
        entries = log_files.get_entries()
        assert [(e.id, e.size_bytes) for e in entries] == [(0, on_disk.stat().st_size)]
        assert entries[0].date.startswith(on_disk.parent.name)  # ISO 8601 UTC: YYYY-MM-DDTHH:MM:SSZ

        done = threading.Event()
        results: list = []

        def progress(result, data, _ud) -> None:
            results.append(result)
            if result != LogFilesResult.NEXT:
                done.set()

        target = tmp_path / "download.ulg"
        log_files.download_log_file_async(entries[0], str(target), progress)
        if not done.wait(30):
            raise E2EError(f"download did not finish: {results[-3:]}")
        assert results[-1] == LogFilesResult.SUCCESS
        assert target.read_bytes() == on_disk.read_bytes()

        log_files.erase_all_log_files()
        drone.wait(lambda: not on_disk.exists(), 5.0, "log erased")
        with pytest.raises(Exception, match="NO_LOGFILES"):
            log_files.get_entries()
        log_files.destroy()
    finally:
        if drone is not None:
            drone.close()
        sitl.stop()
