"""Sec 3.4's control loops.

* :func:`run_control`: the uncertain-environment loop (Steps 1-8) on fixed fault probabilities;
  :func:`learn_wiring`: Steps 2-4 on its data.
* :func:`run_coupled`: the wiring re-learnt online, the decision network rebuilt, joint Step 8 decisions.
* :func:`run_beliefs_control`: faults redrawn every episode, the exact posterior as the policy's belief input.
"""

from bnrl.control.beliefs import calibration, run_beliefs_control
from bnrl.control.coupled import COUPLED_CONTROLLERS, CoupledConfig, CoupledRun, run_coupled
from bnrl.control.loop import (
    CONTROLLERS,
    ControlConfig,
    ControlRun,
    actuator_network,
    atma_policy,
    command_table,
    fault_estimates,
    run_control,
    run_control_result,
)
from bnrl.control.wiring import learn_wiring, wiring_frame

__all__ = ["CONTROLLERS", "COUPLED_CONTROLLERS", "ControlConfig", "ControlRun", "CoupledConfig", "CoupledRun",
           "actuator_network", "atma_policy", "calibration", "command_table", "fault_estimates", "learn_wiring",
           "run_beliefs_control", "run_control", "run_control_result", "run_coupled", "wiring_frame"]
