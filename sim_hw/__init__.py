"""The other end of every device: the simulated orchard, vehicle, sensors and drives."""
