"""The Delta in Pinocchio, built in code: the model (``model``) and the pipeline (``pipeline``); see README.md."""
