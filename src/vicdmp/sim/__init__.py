"""The simulated Panda: robot model and scene, controller, rollouts, scenarios, the liquid's physics."""
