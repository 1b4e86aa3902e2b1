# @package _global_
# The research preset at twice the schedule: 6000 steps, lr / 10 at 60% and 85% of them as in research_cpu. Where
# 3000 steps leave the full model between a tie and 3% ahead of the baseline on the 1,000 test images, 6000 leave it
# 8.6%, 6.5% and 5.9% ahead (seeds 0-2, docs/benchmarks.md "Twice the schedule"): both still learn, the full model more.
# A full-model run took 65-70 minutes on two cores shared with a second run, a baseline 20-30.
#   python -m selfsup_geo.train experiment=research_cpu_long loss=tuned_full_research_fronto_alternative
defaults:
  - research_cpu

trainer:
  max_steps: 6000
model:
  scheduler:
    milestones: [3600, 5100]
