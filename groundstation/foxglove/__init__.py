"""Foxglove live view and scene recording of a drill or a planner's picture."""
