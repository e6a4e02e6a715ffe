"""The uncertain-environment control loop of Sec 3.4 (Steps 1-8): :func:`run_control`; Steps 2-4 on its data:
:func:`learn_wiring`."""

from bnrl.control.loop import (
    CONTROLLERS,
    ControlConfig,
    ControlRun,
    actuator_network,
    atma_policy,
    command_table,
    fault_estimates,
    landmark_policy,
    run_control,
    run_control_result,
)
from bnrl.control.wiring import learn_wiring, wiring_frame

__all__ = ["CONTROLLERS", "ControlConfig", "ControlRun", "actuator_network", "atma_policy", "command_table",
           "fault_estimates", "landmark_policy", "learn_wiring", "run_control", "run_control_result", "wiring_frame"]
