"""The MAPPO critic V_phi as torch modules: the joint critic and the order-invariant team critic."""
