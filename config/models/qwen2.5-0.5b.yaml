# Qwen2.5-0.5B shapes (the ego vehicle's model in the paper). Point `weights` at a
# downloaded Hugging Face folder to use real weights; bench_llm uses random ones.
name: qwen2.5-0.5b
hidden_size: 896
num_hidden_layers: 24
num_attention_heads: 14
num_key_value_heads: 2
intermediate_size: 4864
vocab_size: 151936
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 32768
