"""The closed loop as named stages (see ``icvs_mj.pipeline.stages``)."""
