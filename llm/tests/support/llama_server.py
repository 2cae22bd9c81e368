"""Serve a GGUF on loopback with llama.cpp's OpenAI-compatible server (the prebuilt
`xllamacpp` wheel), for roep-llm's HTTP integration tests and bench.

usage: llama_server.py MODEL.gguf PORT [THREADS [PARALLEL]]

Prints `READY http://127.0.0.1:PORT` once the model is loaded, then serves until its standard
input closes (the test process exiting closes it) or it is killed.
"""
import os
import sys

import xllamacpp as xlc

model, port = sys.argv[1], int(sys.argv[2])
threads = int(sys.argv[3]) if len(sys.argv) > 3 else 2
params = xlc.CommonParams()
params.model.path = model
params.hostnames = ["127.0.0.1"]
params.port = port
# Each parallel slot gets n_ctx / n_parallel tokens of context.
params.n_ctx = 2048 * (int(sys.argv[4]) if len(sys.argv) > 4 else 1)
# Parallel slots: requests served at once (the scale bench sends several).
params.n_parallel = int(sys.argv[4]) if len(sys.argv) > 4 else 1
params.cpuparams.n_threads = threads
params.cpuparams_batch.n_threads = threads
params.warmup = False
server = xlc.Server(params)
print("READY", server.listening_address, flush=True)
sys.stdin.read()
# The server's native threads would keep the interpreter alive; leave at once.
os._exit(0)
