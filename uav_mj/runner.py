"""Fly a scenario into a run folder (trace, metrics, and the optional video / Rerun outputs)."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_mj.config import located
from uav_mj.errors import ConfigError
from uav_mj.outputs import claim_run_folder, write_run
from uav_mj.scenario import Scenario
from uav_mj.simulation import Simulation


@dataclass(frozen=True)
class FlightRun:
    """What :func:`fly_run` wrote."""

    metrics: dict[str, Any]
    #: the run folder (links resolved)
    folder: Path
    #: the files this flight wrote into it (nothing else is there)
    files: tuple[str, ...]


def fly_run(
    sc: Scenario, out: str | Path, *, force: bool = False, progress: bool = False
) -> FlightRun:
    """Fly ``sc`` once and write its run folder ``out``.

    Always ``scenario.toml``, ``trace.npz``, ``model.xml``, ``metrics.json``; ``flight.mp4``
    when ``sc.output.video`` (rendered during the flight, at the video frame rate, from the
    ``on_sample`` hook: it reads the simulation and never writes to it); ``flight.rrd`` unless
    ``sc.output.rrd`` is false (on a thread: opened during the flight, its columns logged after
    it, beside ``trace.npz``). Video and recording
    timings go into ``metrics.json`` under ``outputs``.

    The folder is claimed with :func:`uav_mj.outputs.claim_run_folder`: a non-empty ``out`` is
    refused unless ``force``, a second writer of it fails at once, and the files appear in
    ``out`` together, replacing what was there, only once they are all written. A scenario
    rejected while the flight is being built leaves nothing behind.

    The trace, metrics and resolved scenario are written even when the flight diverged, and
    even when the video or the recording fails (the error is raised afterwards; a recording
    that failed half-way is not kept).
    """
    with claim_run_folder(out, force=force) as run:
        stage = run.path
        sim = Simulation(sc)
        outputs: dict[str, Any] = {}
        video = None
        if sc.output.video:
            from uav_mj.render import VideoRecorder

            try:
                video = VideoRecorder(sim, sc.output, stage / "flight.mp4")
            except ConfigError as exc:  # e.g. an unknown camera: name the scenario file
                raise located(exc, sc.source) from exc
        # the recording is written on a thread: its fixed part (file, blueprint, legends,
        # geometry) while the flight runs, its columns while this thread writes trace.npz and
        # the rest. MuJoCo's step, Rerun's encoder and file threads, zlib and the file writes
        # all run outside the GIL, so on a multi-core machine the recording adds little wall
        # time (docs/outputs.md "Cost"); metrics.json, which carries its timings, waits for it
        job = _RecordingJob(sim, stage / "flight.rrd", video=sc.output.video) if sc.output.rrd \
            else None
        try:
            res = sim.run(
                progress=progress,
                on_sample=video,
                sample_every=video.sample_every if video is not None else 0,
            )
        except BaseException:
            if job is not None:
                job.abandon()
            raise
        finally:
            if video is not None:
                video.close()  # a finished mp4 even when the flight raised
        if video is not None:
            outputs.update(video.stats())
        error: list[Exception] = []
        finish = None
        if job is not None:
            good = video is not None and video.error is None  # a broken mp4 is not embedded
            finish = job.finish(res, video.path if good else None,
                                video.frame_times if good else None, outputs, error)
        try:
            metrics = write_run(res, stage, extra={"outputs": outputs} if outputs else None,
                                finish=finish)
        except OSError as exc:  # a full disk, say: one line, and the old folder stays
            raise run.error(exc) from exc
        files = run.publish()
    if video is not None and video.error is not None:
        from uav_mj.render import RenderError

        raise RenderError(
            f"{run.target / 'flight.mp4'}: video stopped after {video.n_frames} frames: "
            f"{video.error}"
        ) from video.error
    if error:
        raise error[0]
    return FlightRun(metrics=metrics, folder=run.target, files=tuple(files))


class _RecordingJob:
    """``flight.rrd`` on a thread of its own (:class:`uav_mj.rerun_log.Recording`): opened at
    once, from the flight's :meth:`~uav_mj.simulation.Simulation.result_stub`; its columns when
    :meth:`finish` hands it the result. Its error is re-raised by the caller once the rest of
    the run folder is written; half a recording is no file."""

    def __init__(self, sim: Simulation, path: Path, *, video: bool):
        self.path = path
        self._stub = sim.result_stub()
        self._video = video
        self._go = threading.Event()
        self._job: tuple[Any, ...] | None = None  # (res, video_path, frame_times); None: abandon
        self.error: list[Exception] = []
        self.timings: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._work, name="uav-mj rrd", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        from uav_mj.rerun_log import Recording

        rec = None
        try:
            rec = Recording(self._stub, self.path, video=self._video)
            self._go.wait()
            if self._job is not None:
                res, video_path, frame_times = self._job
                self.timings = rec.finish(res, video_path=video_path, frame_times=frame_times)
                return
        except Exception as exc:  # re-raised in the caller's thread
            self.error.append(exc)
        if rec is not None:
            rec.close()
        self.path.unlink(missing_ok=True)

    def abandon(self) -> None:
        """The flight raised: close the recording, remove the file, wait for the thread."""
        self._go.set()
        self._thread.join()

    def finish(self, res: Any, video_path: Any, frame_times: Any, outputs: dict[str, Any],
               error: list[Exception]) -> Callable[[], dict[str, Any]]:
        """Hand the finished flight to the thread; returns the function that joins it and gives
        the recording's timings (``{}`` when it failed: the exception goes into ``error``)."""
        self._job = (res, video_path, frame_times)
        self._go.set()

        def join() -> dict[str, Any]:
            self._thread.join()
            if self.error:
                error.extend(self.error)
                return {}
            got = self.timings
            got["rrd_fraction_of_flight"] = got["rrd_s"] / res.wall_s if res.wall_s > 0 \
                else math.nan
            outputs.update(got)
            return {"outputs": outputs}

        return join


def fly_to_folder(
    sc: Scenario, out: str | Path, *, progress: bool = False, force: bool = False
) -> dict[str, Any]:
    """:func:`fly_run`, returning the metrics only."""
    return fly_run(sc, out, force=force, progress=progress).metrics
