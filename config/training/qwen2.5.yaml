# Training recipe for the paper's backbones (Qwen2.5-7B infrastructure, Qwen2.5-0.5B ego, from
# their Hugging Face folders: train_dhvlm --llm DIR), with the paper's learning rates (§4.1):
# 1e-5 for stage 1 and 1e-4 for stage 2 on the pretrained backbones; AdamW weight decay 0.03.
# Step counts are a starting point for a GPU-less host's patience, not the paper's schedule.
stage1:
  learning_rate: 1.0e-5
  weight_decay: 0.03
  warmup_steps: 100
  steps: 2000
  batch_size: 4
  grad_clip: 1.0
  checkpoint_every: 50
  validate_every: 200
stage2:
  learning_rate: 1.0e-4
  weight_decay: 0.03
  warmup_steps: 100
  steps: 2000
  batch_size: 8
  grad_clip: 1.0
  checkpoint_every: 50
  validate_every: 200
stage3:
  learning_rate: 1.0e-4
  weight_decay: 0.03
  warmup_steps: 100
  steps: 2000
  batch_size: 8
  grad_clip: 1.0
  checkpoint_every: 50
  validate_every: 200
  ratio: 5
  max_guidance_age_s: 0.5
