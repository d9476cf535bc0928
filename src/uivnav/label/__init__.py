"""Labelling: the diver's web GUI (:mod:`.server`), the label file (:mod:`.labels`), the dataset
frames it shows (:mod:`.frames`) and the programmed expert labeller (:mod:`.expert`)."""
