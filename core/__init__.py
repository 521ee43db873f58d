"""crdesign's numerical engine: kinematics, reachability, objectives and optimisers."""
