"""J: the frozen V-JEPA2 encoder (transformers' VJEPA2Model) and a per-episode latent cache.

An image becomes latent tokens: it is resized to crop x crop (the whole field of view is kept:
a squash resize, not V-JEPA2's centre crop, so nothing at the image edges - a gripper, the bowl -
is lost), normalised with the ImageNet mean/std V-JEPA2 was trained with, repeated to fill one
tubelet of 2 frames, and encoded to (crop/16)^2 tokens. As V-JEPA 2 does for its targets, the
output tokens are layer-normalised (no affine), so every latent element is on a unit scale; that
is what lets the reward compare latents with a mean absolute error per element (reward.py).
Several cameras: each is encoded alone and the token sequences are concatenated in config order.

Latents are stored in float16 (episode encodings in memory and in the file cache; consumers cast
to float32), and encode_images rounds through float16 too, so every path gives the same values.
The relative error of float16 on unit-scale values (~5e-4) is far below the L1 distances the
reward compares.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from atomvla_core.data.episode import Episode
from atomvla_core.world_model.config import EncoderConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
LATENT_DTYPE = torch.float16


def _build_vjepa2(cfg: EncoderConfig):
    from transformers import VJEPA2Config, VJEPA2Model

    if cfg.pretrained_dir:
        path = Path(cfg.pretrained_dir)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(
                f"V-JEPA2 directory {path} has no config.json; point pretrained_dir at a local copy of "
                "e.g. facebook/vjepa2-vitl-fpc64-256 (weights are never downloaded)"
            )
        if not any(path.glob("*.safetensors")):
            raise FileNotFoundError(f"V-JEPA2 directory {path} has no *.safetensors weights (pickle files are refused)")
        return VJEPA2Model.from_pretrained(str(path), local_files_only=True, use_safetensors=True)
    vcfg = VJEPA2Config(
        crop_size=cfg.crop_size,
        patch_size=cfg.patch_size,
        tubelet_size=cfg.tubelet_size,
        hidden_size=cfg.hidden_size,
        num_hidden_layers=cfg.num_hidden_layers,
        num_attention_heads=cfg.num_attention_heads,
        mlp_ratio=cfg.mlp_ratio,
        frames_per_clip=cfg.tubelet_size,
        # The masked-prediction head is never used here; keep it minimal.
        pred_hidden_size=max(cfg.num_attention_heads, 16),
        pred_num_attention_heads=1,
        pred_num_hidden_layers=1,
    )
    gen_state = torch.random.get_rng_state()
    torch.manual_seed(cfg.init_seed)
    try:
        model = VJEPA2Model(vcfg)
    finally:
        torch.random.set_rng_state(gen_state)
    return model


class LatentEncoder(torch.nn.Module):
    """Frozen V-JEPA2: images -> layer-normalised latent tokens (B, tokens, D). Always eval, no grad."""

    def __init__(self, cfg: EncoderConfig, state_dict: dict[str, torch.Tensor] | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.vjepa2 = _build_vjepa2(cfg)
        if state_dict is not None:
            self.vjepa2.load_state_dict(state_dict)
        vc = self.vjepa2.config
        self.crop_size = int(vc.crop_size)
        self.patch_size = int(vc.patch_size if isinstance(vc.patch_size, int) else vc.patch_size[0])
        self.tubelet_size = int(vc.tubelet_size)
        self.latent_dim = int(vc.hidden_size)
        self.tokens_per_camera = (self.crop_size // self.patch_size) ** 2
        self.tokens_per_frame = self.tokens_per_camera * len(cfg.cameras)
        self.register_buffer("_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.requires_grad_(False)
        self.eval()
        self._fingerprint: str | None = None

    def train(self, mode: bool = True) -> "LatentEncoder":  # frozen: never leaves eval mode
        return super().train(False)

    def preprocess(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (B, tubelet, 3, crop, crop) float, normalised, frame repeated."""
        x = torch.as_tensor(images)
        if x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"expected images (B, H, W, 3), got {tuple(x.shape)}")
        x = x.to(self._mean.device).permute(0, 3, 1, 2).float().div_(255.0)
        if x.shape[-2:] != (self.crop_size, self.crop_size):
            x = F.interpolate(
                x, size=(self.crop_size, self.crop_size), mode="bilinear", antialias=True, align_corners=False
            )
        x = (x - self._mean) / self._std
        return x.unsqueeze(1).expand(-1, self.tubelet_size, -1, -1, -1)

    @torch.no_grad()
    def encode_images(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """One camera: (B, H, W, 3) uint8 -> (B, tokens_per_camera, D), layer-normalised, float16-rounded."""
        dtype = next(self.vjepa2.parameters()).dtype
        h = self.vjepa2.encoder(pixel_values_videos=self.preprocess(images).to(dtype)).last_hidden_state
        h = F.layer_norm(h.float(), (h.shape[-1],))
        return h.to(LATENT_DTYPE).float()

    @torch.no_grad()
    def encode_views(self, views: dict[str, np.ndarray | torch.Tensor]) -> torch.Tensor:
        """All configured cameras: name -> (B, H, W, 3) -> (B, tokens_per_frame, D)."""
        missing = [c for c in self.cfg.cameras if c not in views]
        if missing:
            raise KeyError(
                f"world-model encoder needs cameras {list(self.cfg.cameras)}; missing {missing} "
                f"(have {sorted(views)}); set cameras in the world-model config"
            )
        return torch.cat([self.encode_images(views[c]) for c in self.cfg.cameras], dim=1)

    @torch.no_grad()
    def encode_episode(self, episode: Episode, progress: bool = False) -> torch.Tensor:
        """Every frame of an episode -> (T, tokens_per_frame, D) in the storage dtype float16, on the
        CPU (ViT-L at 256 px: 0.5 MB per frame and camera); consumers cast to float32."""
        views = {c: episode.images[c] for c in self.cfg.cameras if c in episode.images}
        if len(views) != len(self.cfg.cameras):
            self.encode_views(views)  # raises the actionable KeyError
        T, bs = len(episode), max(1, self.cfg.encode_batch)
        chunks = range(0, T, bs)
        if progress:
            from tqdm import tqdm

            chunks = tqdm(chunks, desc="encode frames", unit="batch", leave=False)
        out = [self.encode_views({c: v[s : s + bs] for c, v in views.items()}).to(LATENT_DTYPE).cpu() for s in chunks]
        return torch.cat(out, 0)

    def fingerprint(self) -> str:
        """Identifies the encoder (config + weights), so cached latents of another encoder are never reused."""
        if self._fingerprint is None:
            h = hashlib.blake2b(digest_size=12)
            h.update(json.dumps(self.vjepa2.config.to_dict(), sort_keys=True, default=str).encode())
            h.update(json.dumps(list(self.cfg.cameras)).encode())
            for name, t in sorted(self.vjepa2.state_dict().items()):
                h.update(name.encode())
                h.update(t.detach().cpu().contiguous().float().numpy().tobytes())
            self._fingerprint = h.hexdigest()
        return self._fingerprint

    def encoder_state_dict(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().contiguous() for k, v in self.vjepa2.state_dict().items()}


def episode_key(episode: Episode, cameras: tuple[str, ...]) -> str:
    """Content hash of the frames the encoder sees (cheap next to encoding them)."""
    h = hashlib.blake2b(digest_size=12)
    for c in cameras:
        img = episode.images.get(c)
        if img is None:
            raise KeyError(f"episode has no camera {c!r} (has {sorted(episode.images)})")
        h.update(f"{c}:{img.shape}".encode())
        h.update(np.ascontiguousarray(img).data)
    return h.hexdigest()


def _raise_open_file_limit() -> None:
    """Soft RLIMIT_NOFILE up to the hard one (a mapped cache entry keeps its file open; 1024 is
    the usual soft default, fewer than a dataset's episodes)."""
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        if hard == resource.RLIM_INFINITY or hard > soft:
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard if hard != resource.RLIM_INFINITY else 1 << 20, hard))
    except (ImportError, ValueError, OSError):
        pass


class LatentCache:
    """Per-episode-frame encodings: in memory, plus an optional directory of memory-mapped .npy files
    `<encoder fingerprint>/<episode content hash>.npy` holding the latents (T, tokens, D) float16.

    With a directory, what `get` returns is backed by the file (np.load mmap_mode "c"): the OS pages
    frames in as training touches them, so a dataset's latents need not fit in RAM; a cache written
    by another encoder (weights, resolution, frames per clip: the fingerprint) is never read, and an
    entry whose frame count disagrees with the episode is encoded again."""

    def __init__(self, encoder: LatentEncoder, cache_dir: str | Path | None = None) -> None:
        self.encoder = encoder
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._mem: dict[str, torch.Tensor] = {}
        self.hits = 0
        self.misses = 0
        if self.cache_dir is not None:
            _raise_open_file_limit()  # every mapped entry holds a file descriptor

    def _path(self, key: str) -> Path | None:
        if self.cache_dir is None:
            return None
        return self.cache_dir / self.encoder.fingerprint() / f"{key}.npy"

    @staticmethod
    def _map(path: Path) -> torch.Tensor:
        # copy-on-write map: torch gets a writable view (no warning), the file is never modified
        arr = np.load(path, mmap_mode="c")
        if arr.dtype != np.float16 or arr.ndim != 3:
            raise ValueError(f"{path}: not a latent cache entry (dtype {arr.dtype}, shape {arr.shape})")
        return torch.from_numpy(arr)

    def get(self, episode: Episode, progress: bool = False) -> torch.Tensor:
        key = episode_key(episode, self.encoder.cfg.cameras)
        if key in self._mem:
            self.hits += 1
            return self._mem[key]
        path = self._path(key)
        if path is not None and path.is_file():
            try:
                z = self._map(path)
            except (ValueError, EOFError):
                z = None  # damaged or foreign: encode again below (an OSError, e.g. too many open files, is raised)
            if z is not None and z.shape[0] == len(episode):
                self.hits += 1
                self._mem[key] = z
                return z
        self.misses += 1
        z = self.encoder.encode_episode(episode, progress=progress).to(LATENT_DTYPE)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            # a temp name of its own: several processes (DDP ranks) may write the same entry at once
            fd, name = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp.npy")
            with os.fdopen(fd, "wb") as f:
                np.save(f, z.contiguous().numpy())
            os.replace(name, path)
            z = self._map(path)  # keep the file-backed view, not the in-RAM copy
        self._mem[key] = z
        return z

    def get_all(self, episodes: list[Episode], progress: bool = True) -> list[torch.Tensor]:
        it = episodes
        if progress:
            from tqdm import tqdm

            it = tqdm(episodes, desc="encode episodes (V-JEPA2)", unit="ep")
        return [self.get(ep) for ep in it]
