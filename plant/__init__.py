"""The plant: true physics with disturbances, the actuator-side packet buffers, the sensors."""
