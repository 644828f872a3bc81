"""Engine-backed pipelines: the Delta robot built in third-party multibody engines (Exudyn, MuJoCo)."""
