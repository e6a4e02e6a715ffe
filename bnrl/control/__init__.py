"""The uncertain-environment control loop of Sec 3.4 (Steps 1-8): :func:`run_control`."""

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

__all__ = ["CONTROLLERS", "ControlConfig", "ControlRun", "actuator_network", "atma_policy", "command_table",
           "fault_estimates", "landmark_policy", "run_control", "run_control_result"]
