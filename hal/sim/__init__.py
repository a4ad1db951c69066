"""The simulated water-hydraulic rig: the plant (:mod:`hal.sim.plant`), the I/O module around it
(:mod:`hal.sim.device`), its Modbus and valve-board servers, the control channel, ``softhand sim``
(:mod:`hal.sim.app`), a launcher for tests (:mod:`hal.sim.process`) and the in-process twin
(:mod:`hal.sim.twin`). See docs/hal.md.
"""
