# Optimizer node parameters (ROS 2 parameter-file form), parsed into
# furuta_optimizer::OptimizerConfig (unknown keys are rejected).
optimizer:
  ros__parameters:
    method: mobo              # mobo | scalar-bo | sobol
    n_init: 10                # Sobol points before the first model-based suggestion
    iterations: 200           # model-based iterations (paper: 200)
    seed: 0                   # fixes the Sobol points and every random draw of the fits and the acquisition
    objectives: 2             # normalised performance, normalised robustness (both maximised)
    reference_point: [0.0, 0.0]   # reference point of the hypervolume, one value per objective (maximised)
    # Box of the 4 gains θ = [k_alpha, k_beta, k_alpha_dot, k_beta_dot] (u = θ·x). It contains the
    # discrete LQR of Q = diag(1, 10, 0, 0), R = 8, θ ≈ [0.35, -19.7, 0.79, -1.24], up to 6x that LQR;
    # 29 % of uniform draws give a stable sampled linear loop (fewer pass the stability box), so most
    # random gains are unstable, as the paper's box. (A box half as wide put the front on its edges.)
    bounds: [[-2.0, 6.0], [-120.0, 0.0], [-2.0, 6.0], [-12.0, 0.0]]
    model: icm                # icm | independent
    icm_rank: 1               # rank of W in B = W Wᵀ + diag(κ)
    scalarization: objective  # scalar-bo only: objective (EI on scalar_objective) | chebyshev (ParEGO)
    scalar_objective: 0       # performance
    fit:
      restarts: 8             # prior draws screened by log posterior per fit
      refine: 2               # L-BFGS runs: previous optimum + best draw
      max_iters: 60           # L-BFGS iterations per hyperparameter fit
      min_noise_var: 1.0e-6   # noise floor, standardised units
      refit_every: 5          # MAP refit every 5th model-based iteration, conditioned in between (choice: 3x faster)
      refit_every_point_below: 50 # refit at every suggestion while fewer points than this are observed (cheap there; 0: every 5th from the start, config/ablations/refit_every_5th.yaml; measured: README "The optimiser against BoTorch")
    acquisition:
      correlated: false       # true: QMC EHVI on the joint ICM posterior
      qmc_samples: 128        # quasi-Monte Carlo samples of the correlated EHVI
      raw_samples: 1024       # scrambled Sobol candidates
      num_restarts: 6         # L-BFGS-B refinements from the best candidates
      max_iters: 40           # L-BFGS-B iterations per refinement
      pending: believer       # candidates out on other rigs, believer (Kriging believer) | fantasies (averaged over posterior draws), measured in README "Several rigs at once"
      fantasies: 16           # posterior draws at the pending points, with pending = fantasies
    abandoned:                # an evaluation abandoned after its fault retries is never data: its candidate is tried again
      max_in_a_row: 3         # abandoned evaluations in a row that stop the training with the cause (exit 1)
      max_fraction: 0.1       # share of abandoned evaluation attempts that stops the training, range [0, 1]
      min_attempts: 20        # evaluation attempts before that share is checked
