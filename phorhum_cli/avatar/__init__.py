"""Animatable avatars: a reconstruction skinned with its fitted Anny body, written as glTF.

``rig`` transfers the body's skinning weights to the surface, ``pose`` holds named poses and
Anny's kinematics, ``export`` / ``gltf`` write the skinned GLB and its clips, ``animation``
builds the clip and re-posed files of ``phorhum animate``, ``render`` the strip of pictures.
"""
