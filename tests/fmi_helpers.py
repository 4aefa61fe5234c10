"""Driving one FMU in the tests through the master's own FMI wrapper (FMPy underneath)."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Dict, Iterator

from railcosim.fmu import FmuInstance, inspect_fmu


@contextmanager
def fmu_instance(fmu_path: Path, parameters: Dict[str, object] | None = None,
                 initialize: bool = True, name: str = "unit") -> Iterator[FmuInstance]:
    """An FMU instance (initialized with ``parameters`` unless told not to), always freed.

    ``instance.get_value(name)``, ``instance.do_step(t, h)``, ``instance.get_state_bytes()``,
    ``instance.set_state_bytes(b)``; ``instance.messages`` holds the FMU's log lines.
    Failures raise ``master.fmu.FmuError`` whose message includes the FMU log.
    """
    instance = FmuInstance(inspect_fmu(fmu_path), name)
    try:
        if initialize:
            instance.initialize(parameters or {}, 0.0, None)
        yield instance
    finally:
        instance.close()


def paper_scenario(fmu_paths, **overrides):
    """paper-v80-soft with the test session's FMUs, 0.3 s (``overrides``: dotted keys)."""
    from railcosim.scenario import apply_overrides, load_scenario

    values = {"track_train.fmu": str(fmu_paths["TrackTrain"]),
              "catenary_pantograph.fmu": str(fmu_paths["CatenaryPantograph"]),
              "run.stop_time": 0.3}
    values.update(overrides)
    return apply_overrides(load_scenario("paper-v80-soft"), values)


def short_scenario_file(tmp_path: Path, fmu_paths, name: str = "short",
                        stop_time: float = 0.15, **track_parameters) -> Path:
    """A scenario file ``<name>.toml``: 5 catenary spans, the stiffness step at 5 m, 60 m/s,
    ``stop_time`` seconds; ``track_parameters`` go to [track_train.parameters]."""
    track = "".join(f"{key} = {value!r}\n" for key, value in track_parameters.items())
    path = tmp_path / f"{name}.toml"
    path.write_text(f"""
name = "{name}"
[train]
speed = 60.0
[track_train]
fmu = "{fmu_paths['TrackTrain']}"
[track_train.parameters]
{track}step_position = 5.0
[catenary_pantograph]
fmu = "{fmu_paths['CatenaryPantograph']}"
[catenary_pantograph.parameters]
n_spans = 5
[run]
stop_time = {stop_time!r}
""")
    return path
