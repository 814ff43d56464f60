# ectlab smoke configuration -- one task per suite, three demos per task (2 trained on + 1 held
# out), 32 px images, 4 training updates.
# Runs the whole DAG in minutes on a laptop:
#   snakemake -j2 all --configfile config/smoke.yaml
# Keys not given here come from config/config.yaml (Snakemake merges the two).

seed: 0                  # master seed; every random draw in the pipeline derives from it
suites:                  # task suites to run (any of: spatial, object, goal, long)
  - spatial
  - object
  - goal
  - long
tasks_per_suite: 1       # only the first task of each suite
external_policies:       # the privileged oracle through the bring-your-own-policy interface
  - {name: oracle, factory: "ectlab.eval.external:oracle_policy"}

sim:
  image_size: 32         # square camera resolution in pixels (16..256)
  control_hz: 20         # control frequency in Hz
  physics_dt: 0.002      # MuJoCo physics time step in seconds

demos:
  n_per_task: 3          # successful expert demonstrations kept per task (2 trained on + 1 held out)
  max_attempts_factor: 3 # attempts cap per task = max_attempts_factor * n_per_task
  layout_noise: 0.02     # m, half-width of the uniform object placement noise
  waypoint_noise: 0.005  # m, noise added to the scripted expert's waypoints

resources:
  demo_threads: 1        # threads per demo-generation job
  counterpart_threads: 1 # threads per counterpart-construction job

counterparts:
  max_sources_per_task: 2

training:
  demos_per_task: 2
  heldout_per_task: 1
  grid:
    - {arch: prefix, method: standard, scale: 100, seeds: [0]}
    - {arch: prefix, method: ect_data, scale: 100, seeds: [0]}
    - {arch: prefix, method: ect_loss, scale: 100, seeds: [0]}
    - {arch: prefix, method: standard, scale: 50, seeds: [0]}
    - {arch: cross, method: standard, scale: 100, seeds: [0]}
  steps: 4
  batch_size: 8
  warmup_steps: 1
  checkpoint_every: 2
  mem_mb: 1000

eval:
  episodes_per_task: 1
  probe_episodes_per_rule: 1
  n_envs: 4
  horizon: 20
  posgen:                # position-generalization curve: two distances, one episode each; not in the smoke
    distances_cm: [0, 8] # `all` (keeps the end-to-end test's job count): `snakemake posgen --configfile
    episodes_per_task: 1 # config/smoke.yaml` builds it
    in_all: false

mech:
  tasks: 3
  cells: [task]
  episodes_per_task: 1
  injection_rollouts: 1

layout_study:            # tiny sizes: one demo per object and mirrored layout
  budget: 16             # B (multiple of 16): 4 per object in the original layout, 1 per object and layout for ECT
  seeds: [0]
  steps: 4
  batch_size: 8
  episodes: {id: 1, sem: 1, attribute: 1, unseen_pos: 1, unseen_obj_pos: 1, swap: 1}
  horizon: 20            # policy steps per episode

rl:                      # tiny PPO post-training: two envs, short episodes, two updates
  n_envs: 2
  rollout_epochs: 1
  rollout_steps: 16      # policy steps per RL episode
  updates: 2
  ppo_epochs: 1
  minibatch: 16
