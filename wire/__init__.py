"""The wire contract shared by every role: key expressions, packet schemas and codec, Zenoh config."""
