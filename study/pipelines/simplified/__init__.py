"""The paper's simplified absolute-coordinate multibody model of the Delta robot (sections 4-8), solved by
our own Newton-Raphson / linear solver: ``rotations`` (angle sequences), ``model`` (bodies, coordinates,
constraints C(q, t) and their analytic Jacobian C_q), ``solver`` (positions, velocities, diagnostics),
``dynamics`` (masses, multipliers, torques), ``forward`` (``mode=forward``: the model reduced to its arm angles
and integrated under torques), ``pipeline`` (the pipeline face). See ``README.md`` in this folder."""
