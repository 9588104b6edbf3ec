"""The simulator that stands in for the hardware: the world it renders
(:mod:`~mmv.sim.world`: configuration, camera, board, occluders), the images
(:mod:`~mmv.sim.render`), the capture protocols (:mod:`~mmv.sim.pantilt`, :mod:`~mmv.sim.arm`),
synthetic sessions in memory (:mod:`~mmv.sim.synthetic`), the folder writer
(:mod:`~mmv.sim.writer`), and the simulated camera of ``mmv capture --simulate``
(:mod:`~mmv.sim.camera`). A new simulated scene goes here."""
