"""Device description: typed, validated dataclasses loaded from a YAML device file.

Every quantity is SI. The schema (field names, units, defaults, ranges) lives here once;
`docs/device-format.md` is generated from it (`memsgyro device-format`), and the loader
reports every problem with the file name, the key path and the allowed range.

Coordinates: the device frame e^F, x and y in the chip plane, z out of plane. The body's
bottom face lies in the plane z = body.z_bottom; its outline is given in x-y.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic import model_validator

Vec3 = tuple[float, float, float]
Interval = Annotated[tuple[float, float], Field(description='[low, high] [m]')]

FACES = ('bottom', 'top', 'x-', 'x+', 'y-', 'y+')
# Face -> (normal axis index, outward sign, the two in-face axes).
FACE_GEOMETRY = {
    'bottom': (2, -1.0, ('x', 'y')), 'top': (2, 1.0, ('x', 'y')),
    'x-': (0, -1.0, ('y', 'z')), 'x+': (0, 1.0, ('y', 'z')),
    'y-': (1, -1.0, ('x', 'z')), 'y+': (1, 1.0, ('x', 'z')),
}
AXES = {'x': 0, 'y': 1, 'z': 2}


class DeviceError(ValueError):
    """A device file that cannot be used; the message names file, key path and allowed range."""


def _unit(unit: str, **extra) -> dict:
    return {'unit': unit, **extra}


class _Strict(BaseModel):
    model_config = ConfigDict(extra='forbid', frozen=True, populate_by_name=True)


class Material(_Strict):
    """Linear-elastic isotropic material: E with either Poisson's ratio or the shear modulus."""

    youngs_modulus: float = Field(gt=0, le=1e13, json_schema_extra=_unit('Pa'),
                                  description="Young's modulus E")
    poisson_ratio: Optional[float] = Field(None, gt=-1.0, lt=0.5, json_schema_extra=_unit('1'),
                                           description="Poisson's ratio; G = E/(2(1+nu))")
    shear_modulus: Optional[float] = Field(None, gt=0, le=1e13, json_schema_extra=_unit('Pa'),
                                           description='shear modulus G (instead of nu)')
    density: Optional[float] = Field(None, gt=0, le=1e5, json_schema_extra=_unit('kg/m^3'),
                                     description='mass density')

    @model_validator(mode='after')
    def _one_of_nu_g(self):
        if (self.poisson_ratio is None) == (self.shear_modulus is None):
            raise ValueError('give exactly one of poisson_ratio or shear_modulus')
        return self

    @property
    def G(self) -> float:
        """Shear modulus; isotropic relation G = E / (2 (1 + nu)) (Timoshenko & Goodier)."""
        if self.shear_modulus is not None:
            return self.shear_modulus
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


class Rectangle(_Strict):
    """Axis-aligned rectangle in the chip plane."""

    x: Interval
    y: Interval

    @field_validator('x', 'y')
    @classmethod
    def _ordered(cls, v):
        if not v[1] > v[0]:
            raise ValueError('needs low < high')
        return v


class Outline(_Strict):
    """Planar outline of the body: a rectangle or a simple polygon (counter-clockwise or not)."""

    rectangle: Optional[Rectangle] = None
    polygon: Optional[list[tuple[float, float]]] = Field(
        None, min_length=3, description='vertices [[x, y], ...] [m]')

    @model_validator(mode='after')
    def _one(self):
        if (self.rectangle is None) == (self.polygon is None):
            raise ValueError('give exactly one of rectangle or polygon')
        return self

    def vertices(self) -> np.ndarray:
        if self.rectangle is not None:
            (x0, x1), (y0, y1) = self.rectangle.x, self.rectangle.y
            return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
        return np.asarray(self.polygon, float)


class Box(_Strict):
    """Bounding box of a body given by its mass properties (for electrode/film placement)."""

    x: Interval
    y: Interval
    z: Interval


class Body(_Strict):
    """The rigid proof mass: an extruded outline, or mass properties given directly."""

    outline: Optional[Outline] = None
    thickness: Optional[float] = Field(None, gt=0, le=0.01, json_schema_extra=_unit('m'))
    density: Optional[float] = Field(None, gt=0, le=1e5, json_schema_extra=_unit('kg/m^3'))
    z_bottom: float = Field(0.0, ge=-0.01, le=0.01, json_schema_extra=_unit('m'),
                            description='z of the bottom face (outline bodies)')
    mass: Optional[float] = Field(None, gt=0, le=1.0, json_schema_extra=_unit('kg'))
    cg: Optional[Vec3] = Field(None, description='centre of mass [m] (direct bodies)')
    inertia: Optional[tuple[Vec3, Vec3, Vec3]] = Field(
        None, description='inertia tensor about the CG, device axes [kg m^2]')
    extent: Optional[Box] = Field(None, description='bounding box (direct bodies) [m]')

    @model_validator(mode='after')
    def _mode(self):
        outline_keys = (self.outline, self.thickness, self.density)
        direct_keys = (self.mass, self.cg, self.inertia, self.extent)
        if all(k is not None for k in outline_keys) and all(k is None for k in direct_keys):
            return self
        if all(k is not None for k in direct_keys) and all(k is None for k in outline_keys):
            J = np.asarray(self.inertia, float)
            if not np.allclose(J, J.T, rtol=1e-9, atol=0):
                raise ValueError('inertia must be symmetric')
            ev = np.linalg.eigvalsh(J)
            if ev.min() <= 0 or ev[0] + ev[1] < ev[2] * (1 - 1e-9):
                raise ValueError('inertia must be positive definite and satisfy the '
                                 'triangle inequality of principal moments')
            return self
        raise ValueError('give either (outline, thickness, density) or '
                         '(mass, cg, inertia, extent)')


class Beam(_Strict):
    """A straight prismatic beam clamped to the frame at one end and to the body at the other."""

    name: str
    frame_point: Vec3 = Field(description='clamp on the frame [m]')
    body_point: Vec3 = Field(description='attachment on the body [m]')
    axis: Optional[Vec3] = Field(None, description='unit vector frame->body; derived if omitted')
    length: Optional[float] = Field(None, gt=0, le=0.1, json_schema_extra=_unit('m'),
                                    description='derived from the points if omitted')
    width: float = Field(gt=0, le=0.01, json_schema_extra=_unit('m'),
                         description='cross-section along width_direction')
    thickness: float = Field(gt=0, le=0.01, json_schema_extra=_unit('m'),
                             description='cross-section along axis x width_direction')
    width_direction: Optional[Vec3] = Field(
        None, description='in-section unit vector of the width; default z x axis')
    material: Union[str, Material] = Field(description='name in `materials` or inline')

    @model_validator(mode='after')
    def _geometry(self):
        d = np.subtract(self.body_point, self.frame_point)
        dist = float(np.linalg.norm(d))
        if dist <= 0:
            raise ValueError('frame_point and body_point coincide')
        if self.length is not None and abs(self.length - dist) > 1e-6 * dist:
            raise ValueError(f'length {self.length} differs from |body_point - frame_point| '
                             f'= {dist:.9g}')
        if self.axis is not None:
            a = np.asarray(self.axis, float)
            if abs(np.linalg.norm(a) - 1) > 1e-6 or np.linalg.norm(np.cross(a, d)) > 1e-6 * dist:
                raise ValueError('axis must be the unit vector from frame_point to body_point')
        return self

    def local_axes(self) -> np.ndarray:
        """Rows: beam axis, width direction, thickness direction (right-handed)."""
        ex = np.subtract(self.body_point, self.frame_point)
        ex = ex / np.linalg.norm(ex)
        if self.width_direction is not None:
            ey = np.asarray(self.width_direction, float)
        else:
            ey = np.cross([0.0, 0.0, 1.0], ex)
            if np.linalg.norm(ey) < 1e-9:
                raise ValueError('beam along z needs width_direction')
        ey = ey - ex * np.dot(ex, ey)
        ey = ey / np.linalg.norm(ey)
        return np.array([ex, ey, np.cross(ex, ey)])

    @property
    def beam_length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.body_point, self.frame_point)))


SixBySix = tuple[tuple[float, float, float, float, float, float], ...]


class Bushing(_Strict):
    """An explicit 6x6 stiffness (and damping) at a body point, device axes, order ux uy uz rx ry rz."""

    name: str
    point: Vec3 = Field(description='attachment point on the body [m]')
    stiffness: SixBySix = Field(description='6x6 [N/m, N/rad, N m/m, N m/rad]')
    damping: Optional[SixBySix] = Field(None, description='6x6, same layout [.. s]')

    @field_validator('stiffness', 'damping')
    @classmethod
    def _psd(cls, v):
        if v is None:
            return v
        K = np.asarray(v, float)
        if K.shape != (6, 6):
            raise ValueError('must be a 6x6 matrix')
        if not np.allclose(K, K.T, rtol=1e-9, atol=1e-300):
            raise ValueError('must be symmetric')
        if np.linalg.eigvalsh(K).min() < -1e-9 * abs(K).max():
            raise ValueError('must be positive semi-definite')
        return v


class FacePatch(_Strict):
    """A rectangle on one face of the body, in that face's two in-plane axes."""

    face: Literal['bottom', 'top', 'x-', 'x+', 'y-', 'y+'] = 'bottom'
    extent: dict[Literal['x', 'y', 'z'], Interval] = Field(
        description='the two in-face coordinates, e.g. {x: [..], y: [..]} for bottom [m]')
    gap: float = Field(gt=0, le=1e-3, json_schema_extra=_unit('m'),
                       description='nominal gap to the fixed counter-surface')

    @model_validator(mode='after')
    def _axes(self):
        want = set(FACE_GEOMETRY[self.face][2])
        if set(self.extent) != want:
            raise ValueError(f'extent of a {self.face} face needs exactly the keys '
                             f'{sorted(want)}')
        for k, (lo, hi) in self.extent.items():
            if not hi > lo:
                raise ValueError(f'extent.{k} needs low < high')
        return self


class SqueezeFilm(FacePatch):
    """Gas film between a body face and the fixed substrate (Blech squeeze + Couette slide)."""

    name: str
    pressure: Optional[float] = Field(None, gt=0, le=1e7, json_schema_extra=_unit('Pa'),
                                      description='ambient pressure; default environment')
    temperature: Optional[float] = Field(None, gt=0, le=2000, json_schema_extra=_unit('K'),
                                         description='gas temperature; default environment')
    viscosity: float = Field(1.846e-5, gt=0, le=1.0, json_schema_extra=_unit('Pa s'),
                             description='dynamic viscosity (air, 300 K)')
    mean_free_path: float = Field(0.068e-6, gt=0, le=1.0, json_schema_extra=_unit('m'),
                                  description='mean free path at mean_free_path_pressure')
    mean_free_path_pressure: float = Field(101325.0, gt=0, le=1e7,
                                           json_schema_extra=_unit('Pa'))
    rarefaction: bool = Field(True, description='Veijola effective viscosity on/off')
    slide_damping: bool = Field(True, description='Couette damping of in-plane motion')
    frequency: Optional[float] = Field(None, gt=0, le=1e9, json_schema_extra=_unit('Hz'),
                                       description='operating frequency; default: the mode '
                                       'that moves the film most')


class Electrode(FacePatch):
    """A fixed plate facing a body face; the body is at 0 V, the plate at its source's voltage."""

    name: str
    source: str = Field(description='voltage source name (e.g. drive, sense_bias)')
    quadrature: int = Field(8, ge=1, le=64, description='Gauss points per direction')


class Environment(_Strict):
    """Ambient conditions shared by films and noise."""

    temperature: float = Field(300.0, gt=0, le=2000, json_schema_extra=_unit('K'))
    pressure: float = Field(101325.0, gt=0, le=1e7, json_schema_extra=_unit('Pa'))


class Device(_Strict):
    """A complete device: body, suspension, films, electrodes and environment."""

    name: str
    description: str = ''
    sources: str = Field('', description='where the numbers come from, which were fitted')
    environment: Environment = Environment()
    materials: dict[str, Material] = {}
    body: Body
    beams: list[Beam] = []
    bushings: list[Bushing] = []
    squeeze_films: list[SqueezeFilm] = []
    electrodes: list[Electrode] = []
    contact_gap_fraction: float = Field(
        0.05, gt=0, lt=1, json_schema_extra=_unit('1'),
        description='a gap below this fraction of nominal counts as contact (pull-in)')

    @model_validator(mode='after')
    def _cross_checks(self):
        for i, b in enumerate(self.beams):
            if isinstance(b.material, str) and b.material not in self.materials:
                raise ValueError(f'beams.{i}.material: unknown material {b.material!r}; '
                                 f'defined: {sorted(self.materials)}')
        if not self.beams and not self.bushings:
            raise ValueError('the body needs at least one beam or bushing')
        names = [e.name for e in self.beams + self.bushings + self.squeeze_films
                 + self.electrodes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f'element names must be unique; repeated: {sorted(dup)}')
        for kind in ('squeeze_films', 'electrodes'):
            for i, patch in enumerate(getattr(self, kind)):
                bad = patch_outside_body(self.body, patch)
                if bad:
                    raise ValueError(f'{kind}.{i} ({patch.name}): lies outside the body: {bad}')
        return self

    def material(self, beam: Beam) -> Material:
        return self.materials[beam.material] if isinstance(beam.material, str) else beam.material

    def source_names(self) -> list[str]:
        return sorted({e.source for e in self.electrodes})


# --- geometry helpers shared by validation and assembly -----------------------------------

def body_box(body: Body) -> np.ndarray:
    """Bounding box [[xmin, xmax], [ymin, ymax], [zmin, zmax]] of the body [m]."""
    if body.outline is not None:
        v = body.outline.vertices()
        return np.array([[v[:, 0].min(), v[:, 0].max()], [v[:, 1].min(), v[:, 1].max()],
                         [body.z_bottom, body.z_bottom + body.thickness]])
    e = body.extent
    return np.array([e.x, e.y, e.z], float)


def face_plane(body: Body, face: str) -> float:
    """Coordinate of a face's plane along its normal axis [m]."""
    axis, sign, _ = FACE_GEOMETRY[face]
    box = body_box(body)
    return float(box[axis, 1] if sign > 0 else box[axis, 0])


def _inside_polygon(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    from matplotlib.path import Path as MplPath
    return MplPath(poly).contains_points(pts, radius=1e-12 * np.ptp(poly).max())


def patch_outside_body(body: Body, patch: FacePatch) -> str:
    """'' if the patch lies on the body face, else a description of what sticks out."""
    box = body_box(body)
    tol = 1e-9 * np.ptp(box, axis=1).max()
    for k, (lo, hi) in patch.extent.items():
        blo, bhi = box[AXES[k]]
        if lo < blo - tol or hi > bhi + tol:
            return f'extent.{k} [{lo:g}, {hi:g}] m exceeds the body [{blo:g}, {bhi:g}] m'
    if body.outline is not None and patch.face in ('bottom', 'top'):
        (x0, x1), (y0, y1) = patch.extent['x'], patch.extent['y']
        g = np.linspace(0.0, 1.0, 9)
        gx, gy = np.meshgrid(x0 + (x1 - x0) * g, y0 + (y1 - y0) * g)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        if not _inside_polygon(body.outline.vertices(), pts).all():
            return 'part of the rectangle is off the body outline'
    return ''


# --- loading -------------------------------------------------------------------------------

def bundled_devices_dir() -> Path:
    """The installed (or source-tree) `config/devices` folder."""
    from memsgyro_sim.config_files import config_dir
    return config_dir() / 'devices'


def bundled_device_names() -> list[str]:
    return sorted(p.stem for p in bundled_devices_dir().glob('*.yaml'))


def resolve_device_path(name_or_path: Union[str, Path]) -> Path:
    """A bundled device name (`midos_gyro`) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.exists():
        if not p.is_file():
            raise DeviceError(f'{p}: no such device file')
        return p
    cand = bundled_devices_dir() / f'{name_or_path}.yaml'
    if cand.is_file():
        return cand
    raise DeviceError(f'{name_or_path!r} is neither a file nor a bundled device; bundled: '
                      f'{", ".join(bundled_device_names())}')


def _range_text(model_cls: type[BaseModel], loc: tuple) -> str:
    """Allowed range and unit of the field at `loc`, read from the schema."""
    cls: Any = model_cls
    info = None
    for part in loc:
        if isinstance(part, int) or cls is None or not hasattr(cls, 'model_fields'):
            continue
        info = cls.model_fields.get(part)
        if info is None:
            return ''
        ann = info.annotation
        cls = next((a for a in _flatten_annotation(ann) if isinstance(a, type)
                    and issubclass(a, BaseModel)), None)
    if info is None:
        return ''
    lo = hi = None
    lo_op = hi_op = ''
    for m in info.metadata:
        for attr, op in (('gt', '>'), ('ge', '>=')):
            if getattr(m, attr, None) is not None:
                lo, lo_op = getattr(m, attr), op
        for attr, op in (('lt', '<'), ('le', '<=')):
            if getattr(m, attr, None) is not None:
                hi, hi_op = getattr(m, attr), op
    extra = info.json_schema_extra or {}
    unit = f' [{extra["unit"]}]' if isinstance(extra, dict) and 'unit' in extra else ''
    if lo is None and hi is None:
        return ''
    parts = []
    if lo is not None:
        parts.append(f'{lo_op} {lo:g}')
    if hi is not None:
        parts.append(f'{hi_op} {hi:g}')
    return f'allowed: {" and ".join(parts)}{unit}'


def _flatten_annotation(ann) -> list:
    args = getattr(ann, '__args__', None)
    if not args:
        return [ann]
    out = []
    for a in args:
        out.extend(_flatten_annotation(a))
    return out


def format_validation_error(source: str, err: ValidationError, model_cls=None) -> str:
    model_cls = model_cls or Device
    lines = []
    for e in err.errors():
        loc = tuple(p for p in e['loc'] if not (isinstance(p, str) and p.startswith(('function',
                                                                                      'tagged'))))
        path = '.'.join(str(p) for p in loc) or '(top level)'
        msg = e['msg']
        if e['type'] == 'extra_forbidden':
            msg = 'unknown key'
        elif e['type'] == 'missing':
            msg = 'missing required key'
        rng = _range_text(model_cls, loc)
        value = f' (got {e["input"]!r})' if e['type'] not in ('missing',) and not isinstance(
            e.get('input'), dict) else ''
        lines.append(f'{source}: {path}: {msg}{value}' + (f'; {rng}' if rng else ''))
    return '\n'.join(lines)


def device_from_dict(data: dict, source: str = '<dict>') -> Device:
    """Validate a parsed device mapping; raise DeviceError listing every problem."""
    if not isinstance(data, dict):
        raise DeviceError(f'{source}: the top level must be a mapping of keys')
    try:
        dev = Device.model_validate(data)
    except ValidationError as err:
        raise DeviceError(format_validation_error(source, err)) from None
    _check_finite(dev, source)
    return dev


def _check_finite(dev: Device, source: str) -> None:
    def walk(obj, path):
        if isinstance(obj, float) and not math.isfinite(obj):
            raise DeviceError(f'{source}: {path}: must be a finite number (got {obj})')
        if isinstance(obj, BaseModel):
            for k in type(obj).model_fields:
                walk(getattr(obj, k), f'{path}.{k}' if path else k)
        elif isinstance(obj, (list, tuple)):
            for i, v in enumerate(obj):
                walk(v, f'{path}.{i}')
        elif isinstance(obj, dict):
            for k, v in obj.items():
                walk(v, f'{path}.{k}')
    walk(dev, '')


def load_device(name_or_path: Union[str, Path]) -> Device:
    """Load and validate a device by bundled name or path; nothing is half-loaded."""
    path = resolve_device_path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise DeviceError(f'{path}: not valid YAML: {err}') from None
    return device_from_dict(data, str(path))


def device_yaml_text(name_or_path: Union[str, Path]) -> str:
    """The device file's text, for storing with a recorded run."""
    return resolve_device_path(name_or_path).read_text()
