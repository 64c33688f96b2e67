"""The bus nodes (plant, controller, brake ECU, recorder), what they share, and the launcher that
runs them as processes."""
