"""The coherent receivers' four photodiodes and the ReceiverReadings fields that carry them.

A receiver's diodes are the detectors ``rx_r<m>_gp``, ``_gm``, ``_hp`` and
``_hm`` of ``photonic_mesh.chip``; ``/chip/receivers`` carries each diode's
currents of all receivers in one field.
"""

from photonic_mesh.structure import RECEIVER_DIODES

# (detector id suffix, ReceiverReadings field), in the message's order: the diodes' own.
RECEIVER_FIELDS = tuple(zip(RECEIVER_DIODES, ('g_plus_a', 'g_minus_a', 'h_plus_a',
                                              'h_minus_a')))
