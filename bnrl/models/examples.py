"""Small, hand-specified Bayesian networks for tutorials and tests (paper Sec 2.1, eqs. 4-5).

``control_system_network`` is a five-node control loop: a hidden ``fault`` and the operating ``load`` drive a
``sensor``; the controller sets the ``actuator`` from the sensor alone; ``damage`` depends on the fault and on
what the actuator did. The fault confounds actuator and damage, so observing "actuator = shutdown" and
forcing it (do) give different answers: the teaching point of the what-if query.
"""

from __future__ import annotations

from bnrl import _quiet  # noqa: F401

CONTROL_SYSTEM_STATES = {
    "fault": ["yes", "no"],
    "load": ["high", "low"],
    "sensor": ["alarm", "normal"],
    "actuator": ["shutdown", "run"],
    "damage": ["yes", "no"],
}


def control_system_network():
    """The sensor-fault-actuator network B = <G, P> as a checked pgmpy ``DiscreteBayesianNetwork``.

    >>> bn = control_system_network()
    >>> sorted(bn.edges())
    [('actuator', 'damage'), ('fault', 'damage'), ('fault', 'sensor'), ('load', 'sensor'), ('sensor', 'actuator')]
    """
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork

    s = CONTROL_SYSTEM_STATES
    bn = DiscreteBayesianNetwork(
        [("fault", "sensor"), ("load", "sensor"), ("sensor", "actuator"), ("fault", "damage"), ("actuator", "damage")]
    )
    bn.add_cpds(
        TabularCPD("fault", 2, [[0.05], [0.95]], state_names={"fault": s["fault"]}),
        TabularCPD("load", 2, [[0.3], [0.7]], state_names={"load": s["load"]}),
        # columns: (fault, load) = (yes, high), (yes, low), (no, high), (no, low)
        TabularCPD(
            "sensor", 2,
            [[0.90, 0.85, 0.15, 0.02],
             [0.10, 0.15, 0.85, 0.98]],
            evidence=["fault", "load"], evidence_card=[2, 2],
            state_names={"sensor": s["sensor"], "fault": s["fault"], "load": s["load"]},
        ),
        TabularCPD(
            "actuator", 2,
            [[0.95, 0.03],
             [0.05, 0.97]],
            evidence=["sensor"], evidence_card=[2],
            state_names={"actuator": s["actuator"], "sensor": s["sensor"]},
        ),
        # columns: (fault, actuator) = (yes, shutdown), (yes, run), (no, shutdown), (no, run)
        TabularCPD(
            "damage", 2,
            [[0.05, 0.60, 0.005, 0.01],
             [0.95, 0.40, 0.995, 0.99]],
            evidence=["fault", "actuator"], evidence_card=[2, 2],
            state_names={"damage": s["damage"], "fault": s["fault"], "actuator": s["actuator"]},
        ),
    )
    bn.check_model()
    return bn
