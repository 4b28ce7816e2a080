"""ament_python packaging of hhbus_plant (built by tools/setup.sh with colcon)."""
import os

from setuptools import find_packages, setup

package_name = 'hhbus_plant'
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


def tree(dest, src):
    """data_files entries installing every file under ``src`` (relative to this file) to ``dest``,
    directory by directory: the data an install tree carries to share/ (issue 28: a moved install
    tree finds it; hhbus_common.data_directory.share_directory)."""
    out = []
    top = os.path.normpath(os.path.join(here, src))
    for root, dirs, files in os.walk(top):
        dirs[:] = sorted(d for d in dirs if not d.startswith(('.', '__')))
        files = sorted(f for f in files if not f.startswith('.'))
        if files:
            rel = os.path.relpath(root, top)
            out.append((dest if rel == '.' else os.path.join(dest, rel),
                        [os.path.relpath(os.path.join(root, f), here) for f in files]))
    return out


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(where=here, exclude=['test', 'test.*']),
    package_data=package_data,
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + tree('share/' + package_name + '/maps', os.path.join('..', '..', '..', 'maps')),
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hhbus developers',
    maintainer_email='hhbus-dev@hhbus.org',
    description='Vehicle, hydraulic units, e-motor, accumulator and efficiency models of the series HST bus; backward quasi-static solver, forward plant, optimisation maps; the plant node (time master in lockstep mode).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant_node = hhbus_plant.plant_node:main',
        ],
    },
)
