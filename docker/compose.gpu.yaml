# GPU workers: layered on compose.yaml.
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 \
#   docker compose -p autolabel -f docker/compose.yaml -f docker/compose.gpu.yaml up -d --build --scale worker=2
# Each worker container sees every GPU of the host; AUTOLABEL_WORKER_PROCESSES=<GPUs> runs one
# process per GPU (auto spreads them), or pin a container with AUTOLABEL_DEVICE=cuda:N.
services:
  worker:
    environment:
      AUTOLABEL_DEVICE: ${AUTOLABEL_DEVICE:-cuda}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
