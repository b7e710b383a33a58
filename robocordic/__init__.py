"""robocordic: CORDIC hardware for robotic computations (Lee & Chang), in Amaranth HDL."""
