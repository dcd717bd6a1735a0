"""Face models: PCA, the shape PDM, the appearance model, the combined model, ``FaceModel``."""

from vsynth.model.appearance import (
    AppearanceModel,
    DetailBank,
    fit_appearance_model,
    normalise_texture,
)
from vsynth.model.build import DEFAULT_REFERENCE_PIXELS, Components, build_face_model
from vsynth.model.combined import CombinedModel, fit_combined_model
from vsynth.model.face import N_PHOTO, N_POSE, FaceModel, load_model
from vsynth.model.pca import PCA, fit_pca
from vsynth.model.quality import image_psnr, psnr, texture_psnr
from vsynth.model.refine import (
    DetailOptions,
    refine_from_textures,
    refine_model,
    sample_textures,
)
from vsynth.model.shape import ShapeModel, fit_shape_model

__all__ = ["AppearanceModel", "DetailBank", "refine_model", "refine_from_textures",
           "sample_textures", "DetailOptions", "fit_appearance_model",
           "normalise_texture", "build_face_model", "Components", "DEFAULT_REFERENCE_PIXELS",
           "CombinedModel", "fit_combined_model", "N_PHOTO", "N_POSE", "FaceModel",
           "load_model", "PCA", "fit_pca", "ShapeModel", "fit_shape_model", "image_psnr",
           "psnr", "texture_psnr"]
