"""Fly a scenario into a run folder (trace, metrics, and the optional video / Rerun outputs)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from uav_mj.outputs import write_run
from uav_mj.scenario import Scenario
from uav_mj.simulation import Simulation


def fly_to_folder(sc: Scenario, out: Path, *, progress: bool = False) -> dict[str, Any]:
    """Fly ``sc`` once and write its run folder; returns the metrics.

    Always ``scenario.toml``, ``trace.npz``, ``model.xml``, ``metrics.json``; ``flight.mp4``
    when ``sc.output.video`` (rendered during the flight, at the video frame rate, from the
    ``on_sample`` hook: it reads the simulation and never writes to it); ``flight.rrd`` unless
    ``sc.output.rrd`` is false (logged in columns after the flight). Video and recording
    timings go into ``metrics.json`` under ``outputs``.

    The trace, metrics and resolved scenario are written even when the flight diverged, and
    even when the video or the recording fails (the error is raised afterwards).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = Simulation(sc)
    outputs: dict[str, Any] = {}
    video = None
    if sc.output.video:
        from uav_mj.render import VideoRecorder

        video = VideoRecorder(sim, sc.output, out / "flight.mp4")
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
                    out / "flight.rrd",
                    video_path=video.path if good else None,
                    frame_times=video.frame_times if good else None,
                )
            )
            outputs["rrd_fraction_of_flight"] = (
                outputs["rrd_s"] / res.wall_s if res.wall_s > 0 else float("nan")
            )
        except Exception as exc:  # keep the trace: write the run folder, then re-raise
            error = exc
    metrics = write_run(res, out, extra={"outputs": outputs} if outputs else None)
    if video is not None and video.error is not None:
        from uav_mj.render import RenderError

        raise RenderError(
            f"{video.path}: video stopped after {video.n_frames} frames: {video.error}"
        ) from video.error
    if error is not None:
        raise error
    return metrics
