# ectlab paper-scale configuration -- the setting reported in the paper.
#   snakemake -j2 all --configfile config/paper.yaml
# Keys not given here come from config/config.yaml (Snakemake merges the two).

seed: 0                  # master seed; every random draw in the pipeline derives from it
suites:                  # task suites to run (any of: spatial, object, goal, long)
  - spatial
  - object
  - goal
  - long
tasks_per_suite: 10      # all ten tasks of each suite

sim:
  image_size: 128        # square camera resolution in pixels (paper scale)
  control_hz: 20         # control frequency in Hz
  physics_dt: 0.002      # MuJoCo physics time step in seconds

demos:
  n_per_task: 54         # successful expert demonstrations kept per task (paper scale: 50 trained on + 4 held out)
  max_attempts_factor: 3 # attempts cap per task = max_attempts_factor * n_per_task
  layout_noise: 0.02     # m, half-width of the uniform object placement noise
  waypoint_noise: 0.005  # m, noise added to the scripted expert's waypoints

resources:
  demo_threads: 1        # threads per demo-generation job
  counterpart_threads: 1 # threads per counterpart-construction job

counterparts:
  max_sources_per_task: null   # every demo

training:
  demos_per_task: 50           # 50 per task, as LIBERO (4 more are held out for validation)
  grid:
    - {arch: prefix, method: standard, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_data, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_loss, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: standard, scale: 50, seeds: [0, 1, 42]}
    - {arch: prefix, method: standard, scale: 25, seeds: [0, 1, 42]}
    - {arch: cross, method: standard, scale: 100, seeds: [0, 1, 42]}
    - {arch: cross, method: ect_data, scale: 100, seeds: [0, 1, 42]}
    - {arch: cross, method: ect_loss, scale: 100, seeds: [0, 1, 42]}
  steps: 30000
  batch_size: 64
  lr: 0.0003
  threads: 2
  warmup_steps: 1000
  checkpoint_every: 1000
  device: auto
  mem_mb: 64000
  runtime: 720
  gpus: 1

eval:
  episodes_per_task: 50        # N = 500 per suite and cell, as in the paper

mech:
  episodes_per_task: 50        # stored episodes per task and cell of the diagnosis suite, as in eval

layout_study:            # the paper's UR5e sizes (App. H.1)
  budget: 400            # 100 per object in one layout, or 25 per object in each of four layouts
  seeds: [0]             # one model per row, as the paper
  steps: 30000
  batch_size: 64
  episodes: {id: 10, sem: 5, attribute: 5, unseen_pos: 10, unseen_obj_pos: 10, swap: 10}

rl:                      # pi-RL as the paper runs it (App. G.4: RLinf's stock PPO recipe for pi0.5, one seed per arm)
  arms:                  # Standard and ECT data (seed not stated; the first seed), the seed-42 ECT data + ECT loss checkpoint
    - {arch: prefix, method: standard, seeds: [0]}
    - {arch: prefix, method: ect_data, seeds: [0]}
    - {arch: prefix, method: ect_loss, seeds: [42]}
  n_envs: 64             # 64 environments
  rollout_epochs: 8      # 8 rollout epochs ...
  rollout_steps: 240     # ... of 240 steps per update
  flow_steps: 3          # 3 flow steps with stochastic sampling
  updates: 40            # 40 PPO epochs (RLinf's global steps: rollout + optimisation)
  minibatch: 2048        # global batch 2048
  device: auto           # a GPU when there is one (the simulators stay on the CPU)
  mem_mb: 32000          # 64 x 8 episodes of 128 px observations are held for each update
                         # from config.yaml, which follows RLinf's stock pi0.5 settings the paper names: learning
                         # rates 5e-6 / 1e-4, one PPO pass per update, clip 0.2, gamma 0.99, GAE lambda 0.95,
                         # gradient clip 1.0, no KL or entropy term; ours, not stock: the noise scale 0.1, Adam's
                         # betas (0.9, 0.999; stock 0.9, 0.95) and no weight decay (stock 0.01)
