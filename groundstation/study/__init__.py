"""`groundstation study`: many generated missions played with and without worst-case attacks."""
