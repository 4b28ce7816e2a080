"""hhbus_bringup: In-process simulation loop, graph launcher, MCAP recorder, replay, reports and the hhbus command-line interface."""
