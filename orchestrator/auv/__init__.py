"""The AUV system of chapter 2: one remote controller, the actuator buffer, DoS on auv/ca and auv/sc."""
