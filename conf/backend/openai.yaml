# Any OpenAI-compatible chat-completions endpoint. null values fall back to OPENAI_MODEL / OPENAI_BASE_URL (base
# URL default https://api.openai.com/v1). The key is read from the environment only (needed except on 127.0.0.1).
_target_: llm_agent.openai_client.OpenAIBackend
kind: openai
model: null               # null: $OPENAI_MODEL or gpt-4o
base_url: null
api_key_env: OPENAI_API_KEY  # the environment variable holding the key (the key itself is never a config value)
timeout_s: 60             # deadline of one request (connect to last byte), not per read
vision: true              # the paper sends the picture; false sends the text scene (text-only models)
temperature: 0.0
max_tokens: 200
max_retries: 3            # retries of transient HTTP failures (429, 5xx, timeouts), exponential back-off
backoff_s: 1.0
json_mode: true           # response_format={"type": "json_object"} (the paper's setting)
image_detail: low         # the paper's setting
