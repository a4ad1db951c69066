"""The simulated water-hydraulic rig: the plant (:mod:`sim.plant`), the I/O module around it
(:mod:`sim.device`), its Modbus and valve-board servers, the control channel, ``softhand sim``
(:mod:`sim.app`), a launcher for tests (:mod:`sim.process`) and the in-process twin
(:mod:`sim.twin`). See docs/hal.md.
"""
