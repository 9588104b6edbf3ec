"""Every file mmv reads or writes: the dataset (:mod:`~mmv.formats.dataset`), the calibration
(:mod:`~mmv.formats.calibration_file`), the measurement and its point cloud
(:mod:`~mmv.formats.measurement_file`), the simulator's truth (:mod:`~mmv.formats.truth`),
other tools' camera and pose files (:mod:`~mmv.formats.camera_files`,
:mod:`~mmv.formats.importer`, :mod:`~mmv.formats.bag_import`, :mod:`~mmv.formats.exporter`),
the input ranges they accept (:mod:`~mmv.formats.limits`), and the safe reads and writes
under all of them (:mod:`~mmv.formats.files`). A new file format goes here."""
