"""The job service: validates, queues and dispatches pick-and-place jobs to the control services (``cspr api``).

Modules: :mod:`schemas` (the REST API's pydantic models), :mod:`planning` (the pick-and-place path and its physics
check), :mod:`capability` (what a robot accepts), :mod:`models` / :mod:`db` (the persistent queue, SQLAlchemy 2 and
Alembic), :mod:`store` (queue operations and the job state machine), :mod:`scheduler` (dispatch over the bus),
:mod:`security` (API tokens and roles), :mod:`app` (the FastAPI application), :mod:`stream` (telemetry WebSocket).
"""
