"""The integrator: fixed-step RK4 over lax.switch, guards, event location and transitions."""
