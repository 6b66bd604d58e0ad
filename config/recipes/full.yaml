# The full method (paper Tables 5-6, first row): HLA over 8 layers, IDLE, 5:1, stage-1 QA of both
# groups. The same as config/training/tiny.yaml, which scripts/train_default_models.sh trains the
# shipped models with; written out so that a results table is built from recipes alone.
# Recipe keys: include/dh_vlm/training/train_config.h.
base: ../training/tiny.yaml
variant: {latent: hla, layers: default, integration: idle, qa_level: fundamental+ego}
