"""Fly a scenario into a run folder (trace, metrics, and the optional video / Rerun outputs)."""

from __future__ import annotations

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
    ``sc.output.rrd`` is false (logged in columns after the flight). Video and recording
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
        try:
            res = sim.run(
                progress=progress,
                on_sample=video,
                sample_every=video.sample_every if video is not None else 0,
            )
        finally:
            if video is not None:
                video.close()  # a finished mp4 even when the flight raised
        if video is not None:
            outputs.update(video.stats())
        error: Exception | None = None
        if sc.output.rrd:
            from uav_mj.rerun_log import write_rrd

            good = video is not None and video.error is None  # a broken mp4 is not embedded
            try:
                outputs.update(
                    write_rrd(
                        res,
                        stage / "flight.rrd",
                        video_path=video.path if good else None,
                        frame_times=video.frame_times if good else None,
                    )
                )
                outputs["rrd_fraction_of_flight"] = (
                    outputs["rrd_s"] / res.wall_s if res.wall_s > 0 else float("nan")
                )
            except Exception as exc:  # keep the trace: write the run folder, then re-raise
                error = exc
                (stage / "flight.rrd").unlink(missing_ok=True)  # half a recording is no file
        try:
            metrics = write_run(res, stage, extra={"outputs": outputs} if outputs else None)
        except OSError as exc:  # a full disk, say: one line, and the old folder stays
            raise run.error(exc) from exc
        files = run.publish()
    if video is not None and video.error is not None:
        from uav_mj.render import RenderError

        raise RenderError(
            f"{run.target / 'flight.mp4'}: video stopped after {video.n_frames} frames: "
            f"{video.error}"
        ) from video.error
    if error is not None:
        raise error
    return FlightRun(metrics=metrics, folder=run.target, files=tuple(files))


def fly_to_folder(
    sc: Scenario, out: str | Path, *, progress: bool = False, force: bool = False
) -> dict[str, Any]:
    """:func:`fly_run`, returning the metrics only."""
    return fly_run(sc, out, force=force, progress=progress).metrics
