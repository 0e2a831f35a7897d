"""The deployment path between a controller and the actuators: sim-to-real command filters, safety zones, sensor
models, servo variation, and the domain randomisation that draws their parameters."""
