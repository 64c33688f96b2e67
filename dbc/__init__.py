"""The rig's interface control document (``aog.dbc``) and the example supplier DBC and signal map
(``examples/``), shipped as package data so that an installed rig (a wheel, not only a checkout)
finds them; ``hil.bus.dbc.shipped`` gives their paths."""
