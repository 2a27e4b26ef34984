"""The coherent receivers' four photodiodes and the ReceiverReadings fields that carry them.

A receiver's diodes are the detectors ``rx_r<m>_gp``, ``_gm``, ``_hp`` and
``_hm`` of ``photonic_mesh.chip``; ``/chip/receivers`` carries each diode's
currents of all receivers in one field.
"""

# (detector id suffix, ReceiverReadings field), in the message's order.
RECEIVER_FIELDS = (('gp', 'g_plus_a'), ('gm', 'g_minus_a'), ('hp', 'h_plus_a'),
                   ('hm', 'h_minus_a'))
