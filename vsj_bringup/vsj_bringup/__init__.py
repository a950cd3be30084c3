"""Closed loop of plant and controller: harness, demos, studies (imports both)."""
