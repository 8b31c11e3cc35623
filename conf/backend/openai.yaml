# Any OpenAI-compatible chat-completions endpoint. null values fall back to OPENAI_MODEL / OPENAI_BASE_URL (base
# URL default https://api.openai.com/v1). The key is read from the environment only (needed except on 127.0.0.1):
# api_key_env names the variable, the key itself is never a config value. Options and defaults: the signature of
# llm_agent.openai_client.OpenAIBackend — model null: $OPENAI_MODEL or gpt-4o; timeout_s: the deadline of one
# request (connect to last byte); vision true: the paper sends the picture (false: the text scene); json_mode and
# image_detail low: the paper's settings; max_retries of transient HTTP failures (429, 5xx, timeouts), backoff_s.
_target_: llm_agent.openai_client.OpenAIBackend
