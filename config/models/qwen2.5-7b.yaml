# Qwen2.5-7B shapes (the roadside unit's model in the paper). Point `weights` at a
# downloaded Hugging Face folder to use real weights; bench_llm uses random ones.
name: qwen2.5-7b
hidden_size: 3584
num_hidden_layers: 28
num_attention_heads: 28
num_key_value_heads: 4
intermediate_size: 18944
vocab_size: 152064
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: false
max_position_embeddings: 32768
