"""The model: parameters, geometry, the four motion states, contact and transitions."""
