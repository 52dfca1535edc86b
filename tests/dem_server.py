"""A tile server for the `dem fetch` tests, on loopback: tiles cut from ../shared/dems under each
source's real naming and layout, served with HTTP Range and an S3-style MD5 ETag, and faults on
request (a connection cut part-way, a corrupt body, a missing tile)."""

from __future__ import annotations

import hashlib
import io
import threading
import zipfile
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np


@dataclass
class Faults:
    cut_once: set[str] = field(default_factory=set)  # paths whose first response stops half-way
    corrupt_once: set[str] = field(default_factory=set)  # paths whose first response is garbage
    corrupt_always: set[str] = field(default_factory=set)
    truncate_always: set[str] = field(default_factory=set)  # served cut short, with a matching length
    etag: bool = True  # send the S3-style MD5 ETag


class TileServer:
    """`files`: URL path → bytes. `requests`: (path, Range header or None) in order."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = dict(files)
        self.faults = Faults()
        self.requests: list[tuple[str, str | None]] = []
        self._served: dict[str, int] = {}
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet
                pass

            def do_GET(self):  # noqa: N802 - http.server's name
                path = self.path.split("?")[0]
                server.requests.append((path, self.headers.get("Range")))
                body = server.files.get(path)
                if body is None:
                    self.send_error(404)
                    return
                n = server._served.get(path, 0)
                server._served[path] = n + 1
                f = server.faults
                if path in f.corrupt_always or (path in f.corrupt_once and n == 0):
                    body = bytes(np.random.default_rng(n).integers(0, 256, len(body), dtype=np.uint8))
                if path in f.truncate_always:
                    body = body[: len(body) * 2 // 3]
                etag = hashlib.md5(server.files[path], usedforsecurity=False).hexdigest()
                start = 0
                rng = self.headers.get("Range")
                if rng and rng.startswith("bytes="):
                    start = int(rng[6:].split("-")[0])
                    if start >= len(body):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(body)}")
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                else:
                    self.send_response(200)
                self.send_header("Content-Length", str(len(body) - start))
                if f.etag:
                    self.send_header("ETag", f'"{etag}"')
                self.end_headers()
                payload = body[start:]
                if path in f.cut_once and n == 0:
                    self.wfile.write(payload[: len(payload) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(payload)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def gets(self, suffix: str = "") -> int:
        return sum(1 for p, _ in self.requests if p.endswith(suffix))

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


# --- tiles cut from the real N44W072 SRTM 3″ tile ---------------------------------------------------
def _hgt_samples(path: Path) -> np.ndarray:
    raw = np.fromfile(path, dtype=">i2")
    n = int(round(np.sqrt(raw.size)))
    return raw.reshape(n, n).astype(np.float64)


def _resample(z: np.ndarray, rows: int, cols: int, step_deg: float, origin_shift: float) -> np.ndarray:
    """Bilinear samples of a 3″ tile (z) at 1″ spacing; (row, col) 0 = the tile's north-west corner."""
    from scipy.ndimage import map_coordinates

    n = z.shape[0] - 1  # 1200 intervals per degree
    r = (np.arange(rows) * step_deg + origin_shift) * n
    c = (np.arange(cols) * step_deg + origin_shift) * n
    rr, cc = np.meshgrid(r, c, indexing="ij")
    return map_coordinates(z, [rr, cc], order=1, mode="nearest")


def srtm3_zip(hgt: Path, name: str) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{name}.hgt", hgt.read_bytes())
    return buf.getvalue()


def srtm1_zip(hgt: Path, name: str) -> bytes:
    z = _resample(_hgt_samples(hgt), 3601, 3601, 1 / 3600, 0.0)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{name}.hgt", np.round(z).astype(">i2").tobytes())
    return buf.getvalue()


def copernicus_cog(hgt: Path, lat: int, lon: int) -> bytes:
    """A GLO-30-like COG: 3600 × 3600 float32, pixel centres on whole arc-seconds from the north-west
    corner (the tile's south row and east column belong to its neighbours), EPSG:4326."""
    from affine import Affine
    from rasterio.io import MemoryFile

    z = _resample(_hgt_samples(hgt), 3600, 3600, 1 / 3600, 0.0).astype(np.float32)
    d = 1 / 3600
    transform = Affine(d, 0, lon - d / 2, 0, -d, lat + 1 + d / 2)
    with MemoryFile() as mem:
        with mem.open(driver="COG", width=3600, height=3600, count=1, dtype="float32", crs="EPSG:4326",
                      transform=transform, compress="deflate", predictor=3) as ds:
            ds.write(z, 1)
        return bytes(mem.read())

