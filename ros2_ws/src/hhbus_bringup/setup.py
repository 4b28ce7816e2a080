"""ament_python packaging of hhbus_bringup (built by tools/setup.sh with colcon)."""
import glob
import os

from setuptools import find_packages, setup

package_name = 'hhbus_bringup'
here = os.path.dirname(os.path.abspath(__file__))

# Data files shipped inside the Python package (CSV cycles, FIS files, YAML, ...):
# every file under a 'data' folder of any sub-package, plus .fis/.yaml/.csv/.json
# files beside the modules.
package_data = {}
for pkg in find_packages(where=here, exclude=['test', 'test.*']):
    pkg_dir = os.path.join(here, *pkg.split('.'))
    patterns = ['*.fis', '*.yaml', '*.yml', '*.csv', '*.json']
    for root, _dirs, files in os.walk(os.path.join(pkg_dir, 'data')):
        rel = os.path.relpath(root, pkg_dir)
        if files:
            patterns.append(os.path.join(rel, '*'))
    package_data[pkg] = patterns


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(where=here, exclude=['test', 'test.*']),
    package_data=package_data,
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # issue 28: what an install tree needs at share/ (a moved tree finds it): the node parameter
        # files and the loopback DDS profile of the repository's config/, the launch file
        ('share/' + package_name + '/config', sorted(glob.glob(os.path.join('..', '..', '..', 'config', '*.*')))),
        ('share/' + package_name + '/launch', sorted(glob.glob(os.path.join('launch', '*.launch.py')))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hhbus developers',
    maintainer_email='hhbus-dev@hhbus.org',
    description='Graph launcher, MCAP recorder, replay, reports and the hhbus command-line interface.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'recorder_node = hhbus_bringup.recorder_node:main',
        ],
    },
)
