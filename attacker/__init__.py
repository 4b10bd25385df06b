"""The attacker proxy: forwards or drops every packet of every attackable edge by a seeded schedule."""
