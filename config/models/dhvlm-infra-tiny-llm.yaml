# Backbone of the default tiny infrastructure model (dhvlm-infra-tiny.yaml): 9 layers, so
# that HLA's default layer set takes the 8 intermediate ones, at the ego's width (1.9 M
# parameters): the size scripts/train_default_models.sh can train from scratch on a 2-core
# CPU within its time budget (a 12 x 256 backbone took 8 s of CPU per stage-1 batch).
name: dhvlm-infra-tiny-llm
hidden_size: 128
num_hidden_layers: 9
num_attention_heads: 4
num_key_value_heads: 2
intermediate_size: 384
vocab_size: 1152
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 4096
