"""Serve a GGUF on loopback with llama.cpp's OpenAI-compatible server (the prebuilt
`xllamacpp` wheel), for roep-llm's HTTP integration tests and bench.

usage: llama_server.py MODEL.gguf PORT [THREADS]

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
params.n_ctx = 2048
params.n_parallel = 1
params.cpuparams.n_threads = threads
params.cpuparams_batch.n_threads = threads
params.warmup = False
server = xlc.Server(params)
print("READY", server.listening_address, flush=True)
sys.stdin.read()
# The server's native threads would keep the interpreter alive; leave at once.
os._exit(0)
