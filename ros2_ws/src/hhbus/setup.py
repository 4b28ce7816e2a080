"""ament_python packaging of hhbus, the Python API (built by tools/setup.sh with colcon)."""
import os

from setuptools import find_packages, setup

package_name = 'hhbus'
here = os.path.dirname(os.path.abspath(__file__))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(where=here, exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hhbus developers',
    maintainer_email='hhbus-dev@hhbus.org',
    description='The hhbus bench as a Python library: simulate, load_run, compare, run plots.',
    license='Apache-2.0',
    tests_require=['pytest'],
)
