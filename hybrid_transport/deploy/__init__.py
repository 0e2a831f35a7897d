"""The deployment path between a controller and the actuators: sim-to-real command filters, safety zones, sensor
models, servo variation, and the domain randomization that draws their parameters."""
