"""Results and logs -> arrays -> metrics -> plots (the only matplotlib user)."""
