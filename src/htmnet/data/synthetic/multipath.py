"""What a time-of-flight lidar (L515) reads on glass: the amplitude-weighted mix of its returns.

A lidar pixel's beam meets a transparent object and comes back along several paths: a share is
reflected by the glass's front surface (a Fresnel glint near normal incidence and a faint
diffuse back-scatter of the surface), a share by its back wall, and what the walls transmit
reaches the opaque surface behind and returns through the glass. The sensor sums the returns
and reports one distance: for returns a few centimetres apart (far below the modulation
wavelength) the amplitude-weighted mean of their depths. Its reading therefore lies between the
glass and the background, never in front of the glass, varies smoothly with the incidence
angle and the wall's thickness over the object, and is rarely missing (the background returns
what the glass does not).

Per return ``k`` at depth ``z_k`` along a pixel's ray (front surface f, back wall w, behind b),
with ``R`` Schlick's Fresnel reflectance at incidence cosine ``c`` and refractive index ``n``,
``m`` the surface's Phong exponent (the mirror glint returns only within ``cos(2 theta)^m`` of
the receiver), ``rho_g`` the glass surface's diffuse back-scatter, ``rho_b`` the infrared albedo
of the surface behind, ``tau`` the one-way transmission of the glass passed on the way
(Fresnel losses at each interface, absorption ``exp(-alpha * path)``):

    a_f = R(c_f) cos(2 theta_f)^m + rho_g c_f
    a_w = tau_fw^2 (R(c_w) cos(2 theta_w)^m + rho_g c_w) (z_f / z_w)^2
    a_b = tau_fb^2 rho_b c_b (z_f / z_b)^2
    reading = (a_f z_f + a_w z_w + a_b z_b) / (a_f + a_w + a_b)

A hollow vessel (a lathe profile) has two interfaces per wall and a glass path of
``wall / cos(theta_t)`` each (``theta_t`` the refracted angle); a solid body has one interface
at its front, one at its back and the chord between them as its path.
"""
from __future__ import annotations

import numpy as np

from htmnet.data.synthetic.geometry import F32


def fresnel_reflectance(cos_incidence: np.ndarray, refractive_index: float) -> np.ndarray:
    """Schlick's approximation of the unpolarised Fresnel reflectance of a dielectric."""
    normal_incidence = ((refractive_index - 1) / (refractive_index + 1)) ** 2
    return normal_incidence + (1 - normal_incidence) * (1 - np.clip(cos_incidence, 0, 1)) ** 5


def refracted_cosine(cos_incidence: np.ndarray, refractive_index: float) -> np.ndarray:
    """Cosine of the refracted angle inside the glass (Snell's law, from air)."""
    sin_squared = (1 - np.clip(cos_incidence, 0, 1) ** 2) / refractive_index ** 2
    return np.sqrt(1 - sin_squared)


def _surface_return(cos_incidence, refractive_index, shininess, backscatter):
    """Glint (mirror reflection within the receiver's acceptance) plus diffuse back-scatter."""
    c = np.clip(cos_incidence, 0, 1)
    glint = fresnel_reflectance(c, refractive_index) * np.maximum(2 * c * c - 1, 0) ** shininess
    return glint + backscatter * c


def lidar_glass_depth(depth_front, cos_front, depth_back, cos_back, depth_behind, cos_behind, *,
                      refractive_index, shininess, backscatter, absorption, wall, infrared_albedo):
    """Depth a lidar reads on transparent pixels, from the geometry along each pixel's ray.

    Args:
        depth_front, cos_front: depth (m) of the glass's front surface and the cosine of the
            incidence angle there, (N,).
        depth_back, cos_back: the object's back wall along the same ray (where the ray leaves
            it; inf where it leaves through the table or nothing is found), (N,).
        depth_behind, cos_behind: the opaque surface behind (inf: nothing), (N,).
        refractive_index, shininess, backscatter, absorption: the object's, each scalar or (N,);
            ``absorption`` in 1/m.
        wall: wall thickness of a hollow vessel (m), or 0 for a solid body, scalar or (N,).
        infrared_albedo: diffuse reflectance of the surfaces behind at the lidar's wavelength.

    Returns:
        (N,) float32 depth, between ``depth_front`` and the farthest return.
    """
    has_back = np.isfinite(depth_back)
    has_behind = np.isfinite(depth_behind)
    z_back = np.where(has_back, depth_back, depth_front)
    c_back = np.where(has_back, cos_back, 1.0)
    r_front = fresnel_reflectance(cos_front, refractive_index)
    r_back = np.where(has_back, fresnel_reflectance(c_back, refractive_index), 0.0)
    hollow = np.asarray(wall) > 0
    path_front = wall / refracted_cosine(cos_front, refractive_index)
    path_back = np.where(has_back, wall / refracted_cosine(c_back, refractive_index), 0.0)
    chord = z_back - depth_front  # a solid body's glass path (depth units: the ray's z is 1)
    # one-way transmission to the back wall, and past it to the surface behind
    to_back = np.where(hollow, (1 - r_front) ** 2 * np.exp(-absorption * path_front),
                       (1 - r_front) * np.exp(-absorption * chord))
    past_back = to_back * np.where(hollow, (1 - r_back) ** 2 * np.exp(-absorption * path_back), 1 - r_back)
    a_front = _surface_return(cos_front, refractive_index, shininess, backscatter)
    a_back = np.where(has_back, to_back ** 2 * _surface_return(c_back, refractive_index, shininess, backscatter)
                      * (depth_front / z_back) ** 2, 0.0)
    z_behind = np.where(has_behind, depth_behind, depth_front)
    a_behind = np.where(has_behind, past_back ** 2 * infrared_albedo * np.clip(cos_behind, 0, 1)
                        * (depth_front / z_behind) ** 2, 0.0)
    total = a_front + a_back + a_behind
    reading = (a_front * depth_front + a_back * z_back + a_behind * z_behind) / np.maximum(total, 1e-12)
    return np.where(total > 0, reading, depth_front).astype(F32)
