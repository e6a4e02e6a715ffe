"""The uncertain-environment control loop of Sec 3.4 (Steps 1-8): :func:`run_control`."""

from bnrl.control.loop import (
    CONTROLLERS,
    ControlConfig,
    actuator_network,
    atma_policy,
    command_table,
    fault_estimates,
    landmark_policy,
    run_control,
)

__all__ = ["CONTROLLERS", "ControlConfig", "actuator_network", "atma_policy", "command_table",
           "fault_estimates", "landmark_policy", "run_control"]
