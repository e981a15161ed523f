"""The inference API the policy node calls (no ROS): load a trained run, feed it frames, get a chunk.

    policy = Policy.load("runs/vla-tiny", device="cpu")
    policy.reset()                                           # a new episode or instruction
    frame = Frame(stamp_ns, {"scene": rgb, "wrist": rgb}, proprio)   # uint8 (h, w, 3) at spec.camera_size
    result = policy.infer([older_frame, frame], "open the drawer", predict_frame=True)
    result.actions      # (horizon, 7) de-normalised, in result.action_space, relative to `frame`'s state
    result.tokens, result.token_probs, result.frame_rgb, result.frame_depth, result.timings_ms

`history` is the last frames, oldest first, one control period apart (spec.control_period_s), as in training;
fewer than spec.history frames repeat the oldest (the dataset's padding at an episode's start). Each frame is
encoded once: its features stay in a per-camera ring buffer keyed by the frame's stamp, so the next call encodes
only the newest frame of each camera. Frames go through the same resize and encoder call as the training
features (ssm_vla.vla.data.encode_images). Timings: encode (new frames), trunk (one pass), head (all Euler steps),
total; with `compile`, the flow head runs under torch.compile.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ssm_vla.robot.description import load_description
from ssm_vla.training.checkpoint import Checkpoint
from ssm_vla.vla.checkpoint import open_checkpoint
from ssm_vla.vla.config import VlaConfig, VlaError, vla_config_from_mapping
from ssm_vla.vla.data import encode_images, state_sha256
from ssm_vla.vla.model import VlaModel
from ssm_vla.vla.pretrained import resolve_policy
from ssm_vla.vla.spec import DeploymentMismatchError, DeploymentSpec


class PolicyInputError(VlaError):
    """An observation the policy cannot act on (names the camera or field and the problem); no chunk comes of it."""


@dataclass(frozen=True)
class Frame:
    """One observation: a stamp (ns; the frame's identity in the feature ring buffer), an RGB image per camera
    (uint8 (h, w, 3)) and the joint state (joint1..6 rad, gripper opening m)."""

    stamp_ns: int
    rgb: Mapping[str, np.ndarray]
    proprio: np.ndarray


@dataclass
class PolicyResult:
    stamp_ns: int  # the newest frame's: the state ee_delta actions are relative to
    actions: np.ndarray  # (horizon, dim) float64, de-normalised, in action_space
    action_space: str
    control_period_s: float
    tokens: np.ndarray | None  # (N, T) int: the latent plan (argmax codes)
    token_probs: np.ndarray | None  # (N, T) float: each chosen code's probability
    frame_rgb: np.ndarray | None  # (S, S, 3) uint8: VisualCoT's predicted frame, when asked
    frame_depth: np.ndarray | None  # (S, S) float32 metres
    timings_ms: dict[str, float] = field(default_factory=dict)  # encode, trunk, head, total


def build_frozen_encoders(config: VlaConfig, image_options: Mapping[str, Any] | None = None):
    """(image encoder, language encoder) named by the config, the image one checked against its stated size."""
    from ssm_vla.encoders import build_image_encoder, build_language_encoder

    spec = config.inputs.image_encoder
    encoder = build_image_encoder(spec.name, **{**spec.options, **(image_options or {})})
    if (encoder.feature_dim, encoder.stride) != (spec.feature_dim, spec.feature_stride):
        raise DeploymentMismatchError(
            f"image encoder {spec.name} with options {spec.options} gives {encoder.feature_dim} channels at stride "
            f"{encoder.stride}; the VLA config states {spec.feature_dim} at {spec.feature_stride}")
    encoder.check_size(config.inputs.image_size, config.inputs.image_size)
    return encoder, build_language_encoder(config.inputs.language_encoder)


def _deployment_spec(checkpoint: Checkpoint) -> DeploymentSpec:
    where = f"{checkpoint.path / 'config.json'} deployment"
    return DeploymentSpec.from_mapping(checkpoint.config["deployment"], where=where)


def read_deployment_spec(path: str | Path) -> DeploymentSpec:
    """What a run, checkpoint or bundled policy (by name) expects of its deployment, without loading weights."""
    return _deployment_spec(open_checkpoint(resolve_policy(path)))


def load_vla(path: str | Path, device: str = "cpu") -> tuple[VlaModel, DeploymentSpec, Checkpoint]:
    """The trained VlaModel (eval mode), its DeploymentSpec and Checkpoint, from a run or checkpoint directory
    (or a bundled policy's name)."""
    checkpoint = open_checkpoint(resolve_policy(path))
    where = str(checkpoint.path / "config.json")
    config = vla_config_from_mapping(checkpoint.config["vla"], where=where)
    spec = _deployment_spec(checkpoint)
    model = VlaModel(config, spec.normalization, spec.action_dim)
    model.load_checkpoint_state(checkpoint.model_state(), saved_config=config, where=str(checkpoint.path))
    return model.to(device).eval(), spec, checkpoint


class Policy:
    """A trained SSM-VLA (or ACT baseline) ready to act; see the module docstring."""

    def __init__(self, model: VlaModel, spec: DeploymentSpec, image_encoder, language_encoder,
                 checkpoint: str = "", compile: bool = False) -> None:
        self.model, self.spec, self.config = model, spec, model.config
        self.image_encoder, self.language_encoder = image_encoder, language_encoder
        self.checkpoint = checkpoint
        self.device = next(model.parameters()).device
        self._features: dict[str, OrderedDict[int, torch.Tensor]] = {c: OrderedDict() for c in spec.cameras}
        self._head = model.flow_head if model.config.action.head == "flow" else None
        if compile and self._head is not None:
            self._head = torch.compile(self._head, dynamic=False)
        self.encoded_frames = 0  # frames run through the image encoder (the rest came from the ring buffer)
        self._gripper_max = load_description().gripper_max_opening  # every action space ends with the opening

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", expected: Mapping[str, Any] | None = None,
             compile: bool = False, image_encoder=None, language_encoder=None) -> Policy:
        """Load a run; `expected` (DeploymentSpec fields, e.g. {"cameras": [...], "camera_size": {...},
        "action_space": ..., "horizon": ..., "control_period_s": ...}) must match, else DeploymentMismatchError
        naming every field. The frozen encoders are built from the config (or given) and the image encoder's
        weights must be the ones the policy was trained with."""
        model, spec, checkpoint = load_vla(path, device)
        problems = spec.mismatches(expected or {})
        if problems:
            raise DeploymentMismatchError(f"{checkpoint.path}: the checkpoint does not fit this deployment: "
                                          + "; ".join(problems))
        if image_encoder is None or language_encoder is None:
            built_image, built_language = build_frozen_encoders(model.config)
            image_encoder, language_encoder = image_encoder or built_image, language_encoder or built_language
        digest = state_sha256(image_encoder)
        if digest != spec.image_encoder_sha256:
            raise DeploymentMismatchError(
                f"{checkpoint.path}: image_encoder_sha256: the policy was trained with {spec.image_encoder} weights "
                f"{spec.image_encoder_sha256[:12]}, the encoder loaded here has {digest[:12]}")
        return cls(model, spec, image_encoder.to(device), language_encoder.to(device), str(checkpoint.path), compile)

    def reset(self) -> None:
        """Forget every frame (a new episode, or a new instruction)."""
        for buffer in self._features.values():
            buffer.clear()

    # ------------------------------------------------------------------------------------------ inputs

    def _check_frame(self, frame: Frame) -> None:
        for cam in self.spec.cameras:
            if cam not in frame.rgb:
                raise PolicyInputError(f"frame {frame.stamp_ns}: no image of camera {cam!r} (the policy reads "
                                       f"{list(self.spec.cameras)})")
            image = frame.rgb[cam]
            want = tuple(self.spec.camera_size[cam])
            if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                raise PolicyInputError(f"camera {cam!r}: expected uint8 RGB (h, w, 3), got "
                                       f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}")
            if tuple(image.shape[:2]) != want:
                raise PolicyInputError(f"camera {cam!r}: image is {image.shape[0]}x{image.shape[1]}, the policy was "
                                       f"trained on {want[0]}x{want[1]} (camera_size)")
        proprio = np.asarray(frame.proprio, dtype=np.float64)
        if proprio.shape != (self.config.inputs.proprio_dim,):
            raise PolicyInputError(f"proprio: expected {self.config.inputs.proprio_dim} values (joint1..6, gripper), "
                                   f"got shape {proprio.shape}")
        if not np.all(np.isfinite(proprio)):
            raise PolicyInputError(f"proprio has NaN/Inf: {proprio.tolist()}")

    def _encode_new(self, frames: Sequence[Frame]) -> None:
        images, keys = [], []
        for frame in {f.stamp_ns: f for f in frames}.values():  # a repeated (padding) frame is encoded once
            for cam in self.spec.cameras:
                if frame.stamp_ns not in self._features[cam]:
                    images.append(torch.from_numpy(np.ascontiguousarray(frame.rgb[cam])))
                    keys.append((cam, frame.stamp_ns))
        if not images:
            return
        by_size: dict[tuple, list[int]] = {}
        for i, image in enumerate(images):
            by_size.setdefault(tuple(image.shape), []).append(i)
        for rows in by_size.values():
            batch = torch.stack([images[i] for i in rows]).permute(0, 3, 1, 2).to(self.device)
            features = encode_images(self.image_encoder, batch, self.config.inputs.image_size)
            for i, f in zip(rows, features):
                cam, stamp = keys[i]
                buffer = self._features[cam]
                buffer[stamp] = f
                while len(buffer) > self.spec.history + 2:  # the ring: a little more than the history
                    buffer.popitem(last=False)
        self.encoded_frames += len(images)

    # ------------------------------------------------------------------------------------------ inference

    @torch.inference_mode()
    def infer(self, history: Sequence[Frame], instruction: str, predict_frame: bool = False,
              noise: torch.Tensor | None = None) -> PolicyResult:
        """A chunk from the last frames (oldest first) and the instruction; see the module docstring."""
        started = time.perf_counter()
        if not history:
            raise PolicyInputError("infer needs at least one frame")
        if not isinstance(instruction, str) or not instruction.strip():
            raise PolicyInputError("no instruction: the policy acts on a language instruction")
        count, limit = self.language_encoder.token_count(instruction), self.language_encoder.config.max_length
        if count > limit:
            raise PolicyInputError(f"the instruction has {count} tokens; {self.spec.language_encoder} takes at most "
                                   f"{limit}")
        frames = list(history)[-self.spec.history:]
        for frame in frames:
            self._check_frame(frame)
        frames = [frames[0]] * (self.spec.history - len(frames)) + frames
        self._encode_new(frames)
        features = torch.stack([torch.stack([self._features[cam][f.stamp_ns] for f in frames])
                                for cam in self.spec.cameras])[None]
        language = self.language_encoder.encode(instruction).to(self.device)
        proprio = torch.as_tensor(np.asarray(frames[-1].proprio, dtype=np.float32), device=self.device)[None]
        encoded = time.perf_counter()
        states = self.model.trunk_states(features, language, proprio)
        tokens = probs = None
        if states.latent is not None:
            p = self.model.latent_logits(states).softmax(-1)[0]
            top = p.max(-1)
            tokens, probs = top.indices.cpu().numpy(), top.values.float().cpu().numpy()
        trunk = time.perf_counter()
        chunk = self._sample(states, noise)
        actions = self.model.normalizer.denormalize_actions(chunk)[0].double().cpu().numpy()
        # "Closed" is an opening of 0 in the data; a regressed or sampled one comes out a hair either side of it,
        # and an executor rightly refuses a whole chunk for -0.1 mm. Clip to the gripper's physical range.
        actions[:, -1] = np.clip(actions[:, -1], 0.0, self._gripper_max)
        head = time.perf_counter()
        frame_rgb = frame_depth = None
        if predict_frame and states.vision is not None:
            cam, size = self.spec.vision_camera, self.spec.vision_size
            from ssm_vla.frames import resize_rgb_uint8

            current = resize_rgb_uint8(torch.from_numpy(np.ascontiguousarray(frames[-1].rgb[cam])), size)
            current = current.permute(2, 0, 1).float().div(255.0).to(self.device)[None]
            out = self.model.decode_frame(states, current)
            frame_rgb = (out.rgb[0].permute(1, 2, 0).clamp(0, 1) * 255).round().byte().cpu().numpy()
            frame_depth = out.depth[0].float().cpu().numpy() if out.depth is not None else None
        done = time.perf_counter()
        if not np.all(np.isfinite(actions)):
            raise PolicyInputError("the policy produced non-finite actions; no chunk")
        timings = {"encode": (encoded - started) * 1e3, "trunk": (trunk - encoded) * 1e3,
                   "head": (head - trunk) * 1e3, "total": (done - started) * 1e3}
        if predict_frame:
            timings["visual_cot"] = (done - head) * 1e3
        return PolicyResult(frames[-1].stamp_ns, actions, self.spec.action_space, self.spec.control_period_s,
                            tokens, probs, frame_rgb, frame_depth, timings)

    def _sample(self, states, noise: torch.Tensor | None) -> torch.Tensor:
        if self._head is None:
            return self.model.sample_actions(states)
        from ssm_vla.vla.flow import euler_sample

        condition = self.model.flow_head.condition(states.action)
        if noise is None:
            noise = torch.randn(1, self.config.action.horizon, self.spec.action_dim, device=self.device)
        head = self._head
        return euler_sample(lambda x, t: head(x, t, condition), noise.to(self.device),
                            self.config.action.denoise_steps)
