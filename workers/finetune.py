"""The fine-tune job: a base model tuned on completed reviews, scored, stored as a candidate.

`jobs.params` (server/models_service.py) holds the base model, the review exports to tune on
and those held out. The run directory `artifacts/finetune/job-<id>` holds the reviewed-sample
cache and the training run; a retried job (its worker died: the stalled-job recovery) resumes
from its `last.pt`. At the end the candidate is scored on `settings.finetune_eval_sets` and on
the held-out reviewed scenes, copied to `artifacts/models/` (atomically), and its models row is
written with the job's success in ONE transaction; a cancelled or failed run removes its
directory and leaves no model.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.db.models import Job, JobStatus, ModelStatus, ModelVersion
from server.queue import JobCancelled, JobFailed, TransientJobError
from server.storage import sha256_of
from workers import labeling
from workers.runner import JobRunner, classify

log = logging.getLogger(__name__)

# share of the job's progress the training takes (the cache before it, scoring after it)
TRAIN_SHARE = (0.1, 0.9)


class FinetuneRunner(JobRunner):
    """Runs fine-tune jobs in a worker process (one at a time, like labeling)."""

    def __init__(
        self,
        *,
        sessions: sessionmaker[Session],
        artifact_dir: Path,
        worker_name: str,
        max_attempts: int,
        sim_data: Path | None = None,
        eval_sets: list[Path] | None = None,
        slow_down_s: float = 0.0,
        threads: int | None = None,
    ) -> None:
        super().__init__(
            sessions=sessions,
            artifact_dir=artifact_dir,
            # a fine-tune labels nothing: its run() trains from the job's base model
            models=labeling.Models(oracle=True, checkpoint=None),
            worker_name=worker_name,
            max_attempts=max_attempts,
            slow_down_s=slow_down_s,
        )
        self.sim_data = sim_data
        self.eval_sets = list(eval_sets or [])
        self.threads = threads

    def run(self, job_id: int, *, attempt: int, should_abort: Callable[[], bool]) -> str:
        with self.sessions.begin() as s:
            job = self._claim(s, job_id)
            if s.scalar(select(ModelVersion.id).where(ModelVersion.job_id == job_id)) is not None:
                job.status, job.progress = JobStatus.succeeded, 1.0
                return JobStatus.succeeded
            params = dict(job.params)
            base = s.get(ModelVersion, params["base_model"])
            if base is None:
                job.status, job.error, job.error_kind = (
                    JobStatus.failed,
                    "base model gone",
                    "bad_input",
                )
                job.finished_at = func.now()
                raise JobFailed(f"job {job_id}: base model {params['base_model']} not found")
            base_info = (base.id, Path(base.checkpoint_path), base.input_kind)
            self._start(job, attempt)
        run_dir = self.artifact_dir / "finetune" / f"job-{job_id}"
        progress = self._progress_writer(job_id, should_abort)
        try:
            row = self._finetune(job_id, params, base_info, run_dir, progress)
            with self.sessions.begin() as s:
                done = s.get(Job, job_id, with_for_update=True)
                assert done is not None
                s.add(ModelVersion(**row))
                done.status = JobStatus.succeeded
                done.progress = 1.0
                done.stage = "done: candidate model"
                done.error = done.error_kind = None
                done.finished_at = func.now()
        except JobCancelled:
            shutil.rmtree(run_dir, ignore_errors=True)
            self._finish(job_id, JobStatus.cancelled, error=None, kind=None)
            raise
        except Exception as exc:
            kind = classify(exc)
            message = f"{type(exc).__name__}: {exc}"
            if kind == "transient" and attempt < self.max_attempts:
                log.warning(
                    "fine-tune %s attempt %d failed (will retry): %s", job_id, attempt, message
                )
                self._finish(job_id, JobStatus.queued, error=message, kind=kind, final=False)
                raise TransientJobError(message) from exc  # the run dir stays: resumed
            shutil.rmtree(run_dir, ignore_errors=True)
            log.error(
                "fine-tune %s failed (%s): %s", job_id, kind, message, exc_info=kind == "internal"
            )
            self._finish(job_id, JobStatus.failed, error=message, kind=kind)
            raise JobFailed(message) from exc
        shutil.rmtree(run_dir, ignore_errors=True)
        return JobStatus.succeeded

    def _finetune(
        self,
        job_id: int,
        params: dict[str, Any],
        base: tuple[int, Path, str],
        run_dir: Path,
        progress: Callable[[float, str], None],
    ) -> dict[str, Any]:
        """Build the samples, train, score, store the checkpoint; the models row to insert."""
        import torch

        from autolabel.model.checkpoint import load_checkpoint
        from autolabel.review_samples import build_review_cache, reviewed_samples, reviewed_scene
        from autolabel.train import evaluate, finetune_config, train
        from schemas.review_export import ReviewExport

        if self.threads:
            torch.set_num_threads(self.threads)
        base_id, base_path, kind = base
        progress(0.0, "reviewed samples")
        scenes = [reviewed_scene(ReviewExport.model_validate(e)) for e in params["exports"]]
        cache = build_review_cache(scenes, run_dir / "reviews-cache", kind=kind)  # type: ignore[arg-type]
        data = cache
        if self.sim_data is not None:
            data = run_dir / "MIX.json"
            parts = [
                {"path": str(Path(self.sim_data).resolve())},
                {"path": cache.name, "repeat": int(params["reviews_repeat"])},
            ]
            data.write_text(json.dumps({"caches": parts}, indent=2) + "\n")
        max_steps = int(params["max_steps"])
        lo, hi = TRAIN_SHARE
        cfg = finetune_config(
            base_path,
            data=data,
            out=run_dir / "train",
            max_steps=max_steps,
            batch_size=int(params["batch_size"]),
            lr=float(params["lr"]),
        )
        result = train(
            cfg,
            resume=True,
            on_step=lambda i: progress(
                lo + (hi - lo) * i.step / max(1, i.total_steps),
                f"train step {i.step}/{i.total_steps}",
            ),
        )
        progress(hi, "scoring")
        model = load_checkpoint(result.model_path)
        figures: dict[str, Any] = {}
        for path in self.eval_sets:
            from autolabel.dataset import load_samples

            figures[f"eval:{Path(path).name}"] = evaluate(model.model, load_samples(path), cfg.grid)
        held = [reviewed_scene(ReviewExport.model_validate(e)) for e in params.get("held_out", [])]
        for sc in held:
            figures[f"held_out:{sc.scene_version}"] = evaluate(
                model.model,
                reviewed_samples(sc, kind=kind),  # type: ignore[arg-type]
                cfg.grid,
            )
        out = self.artifact_dir / "models" / f"model-job-{job_id}.pt"
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        shutil.copyfile(result.model_path, tmp)
        os.replace(tmp, out)
        config = json.loads((cfg.out / "config.json").read_text())
        return {
            "parent_id": base_id,
            "status": ModelStatus.candidate,
            "input_kind": kind,
            "checkpoint_path": str(out),
            "checkpoint_sha256": sha256_of(out),
            "model_version": result.model_version,
            "scene_versions": config.get("scene_versions") or [],
            "sim_mix": config.get("data_mix") or [[str(cache), 1]],
            "train": {
                "steps": result.steps,
                "max_steps": max_steps,
                "seconds": round(result.seconds, 1),
                "last_loss": result.last_loss,
                "batch_size": cfg.batch_size,
                "lr": cfg.lr,
                "dilation_px": cfg.dilation_px,
                "divider_width_px": cfg.divider_width_px,
                "freeze_norm_stats": cfg.freeze_norm_stats,
            },
            "figures": figures,
            "job_id": job_id,
        }
