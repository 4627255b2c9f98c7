"""Diagrams that wire the thesis blocks to the station: grasp (thesis 3.2) and draw (3.3-3.4)."""
