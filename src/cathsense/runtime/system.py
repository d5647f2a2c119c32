"""Assemble a simulated teleoperated system: sim robot in a scene, a master, a glove.

sys_ = build_sim_system(scene="disengage", master="script", script="run.csv",
                        realtime=False, record="run.mcap")
sys_.runtime.run_for(5.0)
sys_.close()
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.devices.glove import open_glove
from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.master import open_master
from cathsense.devices.master.base import MasterDevice
from cathsense.devices.master.web import WebMaster, WebMasterState
from cathsense.devices.robot.sim import SimRobot
from cathsense.kinematics import motor_angles
from cathsense.robot import DEFAULT_ROBOT, Robot, load_robot
from cathsense.runtime.loop import LoopConfig, Runtime
from cathsense.runtime.plants import ProcessPlant
from cathsense.runtime.scene import Scene, load_scene
from cathsense.runtime.targets import setpoint_model

PLANT_RATES_HZ = {"kinematic": 1000.0, "quasistatic": 200.0, "cosserat": 100.0}


@dataclass
class SimSystem:
    robot: Robot
    scene: Scene
    backend: SimRobot
    master: MasterDevice
    glove: GloveDevice
    runtime: Runtime
    recorder: Any = None
    web_state: WebMasterState | None = None
    closed: bool = False

    def close(self) -> None:
        """Stop the loop, hold, glove off, close the recording and the plant (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self.runtime.close()
        try:
            self.glove.close()
        finally:
            self.master.close()
            self.backend.close()
            close = getattr(self.backend.plant, "close", None)
            if close is not None:
                close()
            if self.recorder is not None:
                self.recorder.close()


COSSERAT_PRETENSION_N = 5.0


def build_sim_system(
    *,
    robot: Robot | str = DEFAULT_ROBOT,
    scene: Scene | str = "disengage",
    plant: str = "quasistatic",
    plant_rate_Hz: float | None = None,
    master: str = "web",
    script: str | Path | None = None,
    config: LoopConfig | None = None,
    realtime: bool = True,
    record: str | Path | None = None,
    seed: int = 0,
) -> SimSystem:
    """The sim backend over ``plant`` in ``scene``, a master (``web`` or ``script``), the
    sim glove, the loop, and a recording when ``record`` names a file."""
    rob = load_robot(robot) if isinstance(robot, str) else robot
    sc = load_scene(scene, rob) if isinstance(scene, str) else scene
    cfg = replace(config or LoopConfig(), realtime=realtime)
    if plant == "cosserat" and cfg.pretension_N < COSSERAT_PRETENSION_N:
        # the elastic rod shortens under its cables; a margin keeps every cable taut
        cfg = replace(cfg, pretension_N=COSSERAT_PRETENSION_N)
    rate = plant_rate_Hz or PLANT_RATES_HZ.get(plant, 200.0)
    q0 = sc.start_q
    # start where the loop will hold: the motor angles include the cables' stretch
    theta0 = motor_angles(rob, q0, setpoint_model(rob, cfg.pretension_N).tensions(q0))
    options: dict[str, Any] = {} if plant == "kinematic" else {"scene": sc}
    plant_obj: Any = plant
    if plant in ("quasistatic", "cosserat"):
        # off the loop's thread and GIL; synchronous on a virtual clock (deterministic)
        plant_obj = ProcessPlant(rob, plant, blocking=not realtime, **options)
    elif plant != "kinematic":
        raise ValueError(f"plant: expected kinematic, quasistatic or cosserat, got {plant!r}")
    backend = SimRobot(
        rob,
        plant=plant_obj,
        start_motor_rad=theta0,
        dt_s=min(5e-4, cfg.period_s),
        plant_period_s=max(1.0 / rate, min(5e-4, cfg.period_s)),
        seed=seed,
        clock=time.monotonic if realtime else None,
    )
    backend.open()
    web_state: WebMasterState | None = None
    runtime_clock: list[Any] = []

    def clock() -> float:  # the loop's clock, known once the loop exists
        return float(runtime_clock[0]()) if runtime_clock else 0.0

    mclock = time.monotonic if realtime else clock
    if master == "web":
        web_state = WebMasterState(rob.n_units, beta_max_rad=float(np.min(rob.beta_max)))
        for i in range(rob.n_units):
            web_state.set_joint_target(i, float(q0[i, 0]), float(q0[i, 1]))
        web_state.select_unit(sc.selected_unit)
        dev: MasterDevice = WebMaster(web_state, clock=mclock)
    elif master == "script":
        if script is None:
            raise ValueError("script: the script master needs --script FILE")
        dev = open_master("script", path=script, n_units=rob.n_units, clock=mclock)
    else:
        dev = open_master(master)
    glove = open_glove("sim", clock=mclock)
    recorder = None
    if record is not None:
        from cathsense.io.recording import Recorder, RUNTIME_RATES_Hz

        recorder = Recorder(
            record,
            # serialising in a worker process keeps the JSON encoder off the loop's GIL
            writer="process",
            rates_Hz=RUNTIME_RATES_Hz,
            robot=rob,
            scene=sc.to_dict(),
            settings={
                "loop": _settings(cfg),
                "plant": plant,
                "plant_rate_Hz": rate,
                "master": master,
                "glove": "sim",
                "estimator": {
                    "tension_noise_N": cfg.tension_noise_N,
                    "solve_point": cfg.solve_point,
                    "baseline": "model",
                },
            },
        )
    try:
        rt = Runtime(rob, backend, dev, glove, cfg, recorder=recorder, start_q=q0).open()
    except Exception:
        backend.close()
        if recorder is not None:
            recorder.close()
        raise
    runtime_clock.append(rt.clock)
    return SimSystem(rob, sc, backend, dev, glove, rt, recorder, web_state)


def _settings(cfg: LoopConfig) -> dict[str, Any]:
    s = cfg.safety
    return {
        "rate_Hz": cfg.rate_Hz,
        "realtime": cfg.realtime,
        "feedback": cfg.feedback,
        "late_threshold_s": cfg.late_threshold_s,
        "watchdog_s": s.watchdog_s,
        "motion_scale": s.motion_scale,
        "max_joint_speed_rad_s": s.max_joint_speed_rad_s,
        "tension_limit_N": s.tension_limit_N,
        "render_threshold_Nmm": [m.threshold_Nmm for m in cfg.render.calibration.motors],
        "render_k_Hz_per_Nmm": cfg.render.k_Hz_per_Nmm,
        "render_saturation_Nmm": cfg.render.saturation_Nmm,
    }


__all__ = ["PLANT_RATES_HZ", "SimSystem", "build_sim_system"]
