"""Snakemake script for rule `filmstrips`: rollout filmstrips and videos of one model on one suite."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.pipeline import model_filmstrips  # noqa: E402

p = snakemake.params
paths = model_filmstrips(policy_path=snakemake.input.policy, episode_files=list(snakemake.input.episodes),
                         embeddings=snakemake.input.embeddings, out_dir=snakemake.output[0],
                         episode_ids=list(p.episode_ids), n_frames=p.n_frames, n_exec=p.n_exec,
                         settle_steps=p.settle_steps, horizon=p.horizon,
                         terminate_on_success=p.terminate_on_success, torch_threads=p.torch_threads, seed=p.seed,
                         video=p.video, video_size=p.video_size)
print("\n".join(paths))
