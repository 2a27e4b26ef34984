"""QoS profiles of the graph, one place for every node (DESIGN.md conventions).

Lockstep data (photocurrents, receiver readings, heater commands, /clock) is
reliable so no sample is lost; its depth (1000 samples, about a second at
1 kHz) keeps a sample that a busy reader (the recorder) needs sent again
available for that long. Section states (every ``state_every`` samples
and on each change) are published with the same depth: with telemetry's 50,
a 16x16 bag lost states mid-run while every lockstep topic was whole. State
that late joiners need (section configs) is reliable and transient local.
Telemetry (diagnostics) is reliable with a short queue, and the nodes read
states with it too, so a slow viewer only delays itself. The ground truth
(every ``truth_every`` samples) keeps the lockstep depth, and ``photonic
mvm`` reads it transient local: it needs the messages up to the calibration,
and its volatile reader with 50 once got none (a 4x4 calibration at sample
343; a volatile reader whose half of the match lags misses what came before).

Publishers of lockstep data, ground truth and diagnostics offer
transient-local durability (``LOCKSTEP_PUB``, ``TELEMETRY_PUB``); the nodes'
own readers ask for volatile and get only new messages. The recorder asks
for what its publishers offer, so a writer that matches its reader late
(discovery is two-way, and under load the writer's half can lag: 16x16 bags
lacked the first samples of 7 and 18 heater commands) still sends it what it
already published, up to the depth. Section states stay volatile: offered
transient local, the 255 of a 16x16 mesh cost a third of the graph's speed
(README); their controllers' ``wait_for_observers`` covers the start instead.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
TELEMETRY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
GROUND_TRUTH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP.depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# A value where only the newest counts (the recorder's progress): a lost one is
# superseded by the next, where reliable delivery would hold the next back for a repair.
NEWEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def published(profile: QoSProfile) -> QoSProfile:
    """Return ``profile`` as a publisher offers it: transient-local durability."""
    return QoSProfile(history=profile.history, depth=profile.depth,
                      reliability=profile.reliability,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


LOCKSTEP_PUB = published(LOCKSTEP)
TELEMETRY_PUB = published(TELEMETRY)
GROUND_TRUTH_PUB = published(GROUND_TRUTH)
