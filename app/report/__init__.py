"""The paper's study rerun in simulation (study.py) and written up as a report (reproduce.py)."""
