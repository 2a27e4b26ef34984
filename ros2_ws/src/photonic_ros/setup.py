"""Build script of the photonic_ros ament_python package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'photonic_ros'


def _data_files():
    """Install the ament marker, package.xml, and config/ and launch/ if present."""
    files = [
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ]
    here = os.path.dirname(os.path.abspath(__file__))
    for folder, pattern in (('config', '*.yaml'), ('config', '*.xml'), ('launch', '*.py')):
        found = sorted(glob(os.path.join(folder, pattern), root_dir=here))
        if found:
            files.append((os.path.join('share', package_name, folder), found))
    return files


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=_data_files(),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='photonic_mesh maintainers',
    maintainer_email='maintainers@photonic-mesh.invalid',
    description='Thin ROS glue shared by the nodes: topic names, QoS profiles, the node runner.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['recorder = photonic_ros.recorder:main'],
    },
)
