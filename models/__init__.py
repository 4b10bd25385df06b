"""Models shared by the plant (truth) and the controllers (nominal prediction): the AUV of
chapter 2, the vehicles of chapter 3, the reference trajectories, one RK4 integrator and the
numpy/CasADi-agnostic operations they are written with. Imports no role."""
