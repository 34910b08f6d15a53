# @package _global_
# The fast training path (docs/performance.md): 1024 episodes at once, 1024 updates per batch
# (0.021 updates per decision, half the default's), bf16 autocast of the updates where the CPU
# has native bf16 (precision=auto; fp32 on AVX2, where emulated bf16 is 10x slower). About 3x
# faster at thesis scale on 2 cores (354 s vs 1,047 s). With validation selection (best.pt) its
# agents learn what the defaults' do: over three seeds each, validation cost 0.279 +- 0.029 vs
# 0.272 +- 0.026, every selected policy parking (docs/performance.md). Opt-in: the defaults
# are the thesis' settings; experiment=thesis_comparison trains with these.
#     python -m comanip.train experiment=fast_training id=6
defaults:
  - override /agent: ddqn
agent:
  envs: 1024
  updates_per_batch: 1024
  precision: auto  # bf16 where the CPU has it natively (AMX, AVX-512 BF16), else fp32
