"""The fault-injection soak (``python -m cspr.soak``, ``make soak``): two simulated robots, two job-service
instances on one PostgreSQL database and one Zenoh router, with crashes, link cuts, API floods and e-stops injected
at seeded random times. See docs/operations.md."""
