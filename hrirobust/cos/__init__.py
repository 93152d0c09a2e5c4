"""Context steering (CoS, thesis ch. 7): scale a context's influence on an LLM at inference time.

    models.py    load a causal LM (the default SmolLM2-135M from its GGUF wheel, a hub id, a path)
                 and turn (context, prompt) into the token ids of each branch
    batch.py     forward passes on padded batches, with transformers' KV cache, and the
                 teacher-forced scoring of prompts' answers with each shared prefix run once
    steer.py     pure functions of the branches' logits: CoS log-probabilities, decoding choices,
                 the log-probability of a text on a whole lambda grid
    generate.py  batched, KV-cached CoS generation (cos-generate)
    infer.py     teacher-forced scoring: the lambda posterior (cos-infer) and the posterior over
                 candidate contexts (cos-classify)
    bbq.py       BBQ questions: reading them, the biased answer, prompts, accuracy and bias score
    mcq.py       BBQ-format multiple choice under CoS with an equalising context (cos-mcq)
    tasks.py     user inputs: lambda lists and grids, JSONL files with required fields
    plots.py     the lambda posterior and the BBQ accuracy/bias figure
    testing.py   tiny randomly initialised models and tokenizers for tests and benchmarks
"""
