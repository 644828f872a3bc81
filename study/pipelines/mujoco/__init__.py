"""The Delta as MJCF with equality constraints in MuJoCo: the generator (``mjcf``) and the pipeline; the model files are in models/mujoco/."""
