"""The vehicle fleet of chapter 3: one controller process per vehicle, DoS on the links between agents."""
