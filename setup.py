# Installs the Python package src/transfusion_pose into the devel space (catkin_python_setup).
from setuptools import setup
from catkin_pkg.python_setup import generate_distutils_setup

setup(**generate_distutils_setup(packages=["transfusion_pose", "transfusion_pose.synth"],
                                 package_dir={"": "src"}))
