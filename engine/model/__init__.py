"""The model's laws, states and integrator (docs/model.md 3-6): the beam law and its blocked
kernel, the Hertz contact and the walls, the states the kernels take, the pair list, the one
force pass and the one velocity Verlet, the relaxation's fragment-frame damping, what a fragment
is, and the compile target every kernel is built for."""
