"""The render driver: the front door (render), passes, progressive and
adaptive sampling, and the recorded launches they replay (launch)."""
